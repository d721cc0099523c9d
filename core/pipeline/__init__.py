"""The Manhattan pipeline (METHOD.md steps 1-10); ``reconstruct`` is the entry point."""

from manhattan_mesh.core.pipeline.reconstruct import reconstruct

__all__ = ["reconstruct"]
