"""The exporter protocol and its options (STYLE.md section 3).

An exporter is pure: a reconstruction in, bytes out. It opens no file and no
socket, and the same input gives the same bytes (no timestamps, stable order),
so golden tests can hold. The caller (CLI, service) owns the I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol, get_args

from core.errors import InvalidInput
from core.scene import Reconstruction

Frame = Literal["input", "aligned"]
Include = Literal["structure", "objects", "both"]
Detail = Literal["cuboids", "mesh"]


@dataclass(frozen=True, slots=True)
class ExportOptions:
    """What to export, and in which frame.

    Parameters
    ----------
    frame : "input" or "aligned"
        Frame of exported geometry. ``"input"`` (the default) overlays the
        uploaded data; ``"aligned"`` is the Manhattan frame,
        ``p_aligned = R @ p_input`` (contract, "Frames and units").
    include : "structure", "objects" or "both"
        Room structure (floor, ceiling, walls), objects, or both.
    detail : "cuboids" or "mesh"
        Objects as their cuboids, or as completed meshes where available.
    """

    frame: Frame = "input"
    include: Include = "both"
    detail: Detail = "cuboids"

    def __post_init__(self) -> None:
        for name, kind in (("frame", Frame), ("include", Include), ("detail", Detail)):
            allowed = get_args(kind)
            value = getattr(self, name)
            if value not in allowed:
                raise InvalidInput(
                    f"export option {name} must be one of {', '.join(allowed)}, got {value!r}"
                )


class Exporter(Protocol):
    """A format writer: ``export`` returns the file's bytes.

    Attributes
    ----------
    name : str
        Registry key, lower case (``"glb"``).
    media_type : str
        MIME type of the bytes (``"model/gltf-binary"``).
    suffix : str
        File name suffix with its dot (``".glb"``).
    """

    name: ClassVar[str]
    media_type: ClassVar[str]
    suffix: ClassVar[str]

    def export(self, result: Reconstruction, options: ExportOptions) -> bytes:
        """The exported file's bytes; deterministic for a given input."""
        ...
