"""One exception family for bad input and infeasible requests.

Every message says what was wrong, where (file, field, frame) and what to do.
The CLI turns a :class:`SkyplanError` into one line on stderr and a non-zero exit.

Exit codes: 2 bad input or config, 3 infeasible request, 4 unsafe plan (never exported),
5 the operating system refused (disk full, read-only, permission), 130 / 143 interrupted by
SIGINT / SIGTERM, 1 an internal error (a bug: the line asks for a report; --debug shows it).
"""

from __future__ import annotations

import errno


class SkyplanError(Exception):
    """Bad input or an infeasible request; ``str(err)`` is the one line shown to the user."""

    exit_code = 2

    def __init__(self, what: str, where: str | None = None, fix: str | None = None):
        self.what = what
        self.where = where
        self.fix = fix
        super().__init__(self.line())

    def line(self) -> str:
        parts = [f"{self.where}: {self.what}" if self.where else self.what]
        if self.fix:
            parts.append(self.fix)
        return " ".join(" — ".join(parts).split())  # always one line


class ConfigError(SkyplanError):
    """A configuration file or value is invalid."""


class InputError(SkyplanError):
    """An input file (mesh, depth frame, trajectory, image, artifact) is missing or invalid."""


class InfeasibleError(SkyplanError):
    """The request cannot be satisfied (unreachable viewpoint, battery too small, ...)."""

    exit_code = 3


class SafetyError(SkyplanError):
    """A plan is not safe to fly; it is never written or exported."""

    exit_code = 4


class SystemFault(SkyplanError):
    """The operating system refused a read or write (disk full, read-only, no permission)."""

    exit_code = 5


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; unwinds like KeyboardInterrupt (temporary files are removed
    by the writers' cleanup) and exits 128 + the signal number."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


_OS_FIX = {
    errno.ENOSPC: ("disk full", "free disk space (or use a workspace on another disk) and rerun"),
    errno.EDQUOT: ("disk quota exceeded", "free space within the quota and rerun"),
    errno.EROFS: ("read-only file system", "copy the workspace to a writable place and rerun"),
    errno.EACCES: ("permission denied", "make the folder writable for you (or copy it) and rerun"),
    errno.EPERM: ("operation not permitted", "check the folder's permissions and rerun"),
    errno.EIO: ("input/output error", "check the disk, then rerun the step"),
    errno.ENOENT: ("no such file or folder", "check the path"),
    errno.EISDIR: ("is a folder, expected a file", "check the path"),
    errno.ENOTDIR: ("not a folder", "check the path"),
    errno.EMFILE: ("too many open files", "raise the open-file limit (ulimit -n) and rerun"),
}


def from_os_error(err: OSError) -> SystemFault:
    """One line for an OSError that escaped a step: what the OS said, the file, what to do."""
    what, fix = _OS_FIX.get(err.errno, (err.strerror or type(err).__name__,
                                        "check the file and the disk, then rerun"))
    where = err.filename if err.filename is not None else None
    if err.filename2 is not None:
        where = f"{err.filename} -> {err.filename2}"
    return SystemFault(f"{what} (the step was stopped; earlier outputs are unchanged)",
                       None if where is None else str(where), fix)


class ResourceError(InfeasibleError):
    """A step would need more frames, voxels or memory than allowed; refused before it starts."""
