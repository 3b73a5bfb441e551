"""The project's exceptions: one root, a few kinds. Messages name the file, row or field."""


class UavposeError(Exception):
    """Root of every error uavpose raises on purpose."""


class InputError(UavposeError):
    """Bad input data: a malformed file or row, a NaN, a backwards time step."""


class ConfigError(UavposeError):
    """A config file or value that cannot be used."""


class FilterError(UavposeError):
    """A filter operation refused (non-finite or non-positive-definite quantities)."""
