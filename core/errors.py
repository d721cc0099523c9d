"""One error hierarchy for everything manhattan-mesh raises on purpose.

Every message says what was expected and what arrived. The core never maps
these to HTTP statuses or exit codes; the CLI and ``service/errors.py`` do.
"""

from __future__ import annotations

from typing import ClassVar


class ReconError(Exception):
    """Base of every error raised on purpose by manhattan-mesh."""

    code: ClassVar[str] = "recon_error"


class InvalidInput(ReconError):
    """The input (data or parameters) is not what was expected."""

    code: ClassVar[str] = "invalid_input"


class InputTooLarge(InvalidInput):
    """The input exceeds a configured size limit (bytes, points, pixels)."""

    code: ClassVar[str] = "input_too_large"


class UnsupportedFormat(ReconError):
    """The bytes are not in any format a registered reader understands."""

    code: ClassVar[str] = "unsupported_format"


class UnknownExporter(ReconError):
    """No exporter is registered under the requested name."""

    code: ClassVar[str] = "unknown_exporter"


class ReconstructionFailed(ReconError):
    """The input is valid but no room structure could be found in it."""

    code: ClassVar[str] = "reconstruction_failed"


class SolidFailed(ReconError):
    """A solid could not be built closed and watertight (a broken file is never written)."""

    code: ClassVar[str] = "solid_failed"
