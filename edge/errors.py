"""The one error family of ``edge``.

Every error that ``edge`` raises on purpose derives from :class:`EdgeError`
and also from the matching built-in exception, so callers may catch either.
Messages name the object, the value that was wrong and what to do about it;
the CLI prints them as ``edge: error: <message>`` and exits with status 1.
"""

from __future__ import annotations


class EdgeError(Exception):
    """Root of every error ``edge`` raises deliberately."""


class ConfigError(EdgeError, ValueError):
    """A configuration file, option or parameter is invalid (unknown key, bad value)."""


class InputDataError(EdgeError, ValueError):
    """A user's input file is malformed: a CSV with a bad row, a missing frame, ..."""


class PassError(EdgeError, OSError):
    """A recorded pass is missing, truncated, corrupt or in the wrong state."""


class HardwareError(EdgeError, OSError):
    """A camera, encoder, serial link, I2C sensor or clock failed or is absent."""


class ModelError(EdgeError, ValueError):
    """An ONNX graph, vocabulary or model manifest is invalid or does not match."""


class IndexStoreError(EdgeError, OSError):
    """A localization index (SQLite) is missing, corrupt or of an unknown schema."""


class EvaluationError(EdgeError, ValueError):
    """An evaluation cannot run as asked (too few passes, no ground truth, ...)."""


class BatchError(EdgeError, RuntimeError):
    """Batch work cannot run on its Dask cluster: the scheduler is unreachable, a worker
    runs another ``edge`` or model, lacks a dependency, or cannot see the shared cache."""
