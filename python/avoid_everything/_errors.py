"""The exceptions the engine raises. Each derives from ``AvoidError`` and from
the built-in exception a caller would expect, so ``except ValueError`` and
``except AvoidError`` both catch a bad argument."""


class AvoidError(Exception):
    """Base class of every error raised by avoid_everything."""


class InvalidInputError(AvoidError, ValueError):
    """An argument of the wrong shape, an out-of-range value, a non-finite
    number, or a malformed file."""


class InvalidTypeError(AvoidError, TypeError):
    """An argument of the wrong type or dtype (say, integers for points)."""


class AvoidFileNotFoundError(AvoidError, FileNotFoundError):
    """A file the call needs does not exist."""


class AvoidOSError(AvoidError, OSError):
    """Reading or writing a file failed."""


class DeviceError(AvoidError, RuntimeError):
    """The compute device failed: no adapter, out of memory, a lost device."""
