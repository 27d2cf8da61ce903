"""skyplan: plan multi-drone 3D-scanning flights and measure the reconstructed model."""

__version__ = "0.1.0"
