"""DiffVLA++ model file tools: the GGUF-compatible container the runtime loads (FORMAT.md)."""

from dvr_model.gguf import DType, ModelFile, ModelFileError, ModelWriter, TensorInfo

__all__ = ["DType", "ModelFile", "ModelFileError", "ModelWriter", "TensorInfo"]
