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
