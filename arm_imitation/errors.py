"""Typed errors. Every message names what was wrong and, where there is a finite set, the valid choices."""


class ArmImitationError(Exception):
    """Base class for all errors raised by arm_imitation."""


class UnknownShapeError(ArmImitationError, KeyError):
    """A LASA shape name that does not exist; the message lists the valid names."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class UnreachableMappingError(ArmImitationError, ValueError):
    """A workspace mapping that leaves the reachable annulus or nears the elbow singularity."""


class TorqueSaturationError(ArmImitationError, RuntimeError):
    """The expert needed more torque than the actuator limits allow."""


class SimulationError(ArmImitationError, RuntimeError):
    """MuJoCo reported a warning (NaN state, instability) during a rollout."""


class McapReadError(ArmImitationError, IOError):
    """A demonstration file is truncated, corrupt, or has the wrong schema/metadata."""


class CheckpointError(ArmImitationError, ValueError):
    """A checkpoint that cannot be loaded: missing, tampered, or from another configuration."""


class ConfigError(ArmImitationError, ValueError):
    """An invalid configuration value; the message says which field and what is allowed."""


class DataShapeError(ArmImitationError, ValueError):
    """An array argument with the wrong shape, dtype or mask layout; the message states what was expected."""


class StabilityError(ArmImitationError, ValueError):
    """A matrix that must be Schur stable (or a pair that must be stabilizable) is not, or cannot be certified."""


class UnsafePathError(ConfigError):
    """A name or path that may not reach the file system: not a safe slug, too long, or leaving its root."""


class OutputError(ConfigError):
    """An output folder that cannot be used: a file, not writable, locked by another process, or holding
    files this package did not write."""


class ImplausibleDataError(McapReadError):
    """A demonstration with physically impossible values; the message names the file, topic, step and bound."""


class DatasetError(ArmImitationError, ValueError):
    """A demo folder that is not a sound data set: an incomplete recording, a file name that disagrees with
    its metadata, or a held-out demo that duplicates a training demo."""


class TrainingDivergedError(ArmImitationError, RuntimeError):
    """Training diverged (loss growth, held-out error far above the start) or changed nothing."""


class PlantCheckError(ArmImitationError, RuntimeError):
    """A strict evaluation whose plant-level stability check failed; ``metrics`` holds the full results."""

    def __init__(self, message: str, metrics: dict | None = None) -> None:
        super().__init__(message)
        self.metrics = metrics
