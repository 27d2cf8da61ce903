"""One exception family for bad input and infeasible requests.

Every message says what was wrong, where (file, field, frame) and what to do.
The CLI turns a :class:`SkyplanError` into one line on stderr and a non-zero exit.
"""

from __future__ import annotations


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
        return " — ".join(parts)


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
