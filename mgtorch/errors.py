"""The project's own exception types: every error a user can cause is one of these."""


class MGTorchError(Exception):
    """Base class of every error mgtorch raises on purpose."""


class ConfigError(MGTorchError, ValueError):
    """A configuration value is unknown, missing or out of range."""


class DatasetError(MGTorchError):
    """A dataset file is missing or not in the expected layout."""


class UnknownNameError(MGTorchError, KeyError):
    """A registry lookup (task, variant, policy, adaptation method, ...) failed."""

    def __str__(self) -> str:  # KeyError quotes its message; show it plainly
        return str(self.args[0]) if self.args else ""


class SimulationError(MGTorchError):
    """The simulator became unstable (NaN, divergence): the attempt is problematic."""
