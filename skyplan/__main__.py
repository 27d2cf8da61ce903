from skyplan.cli import main

main()
