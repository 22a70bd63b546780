list(APPEND DVR_KERNEL_SOURCES patch/patch_embed_f32.cpp patch/patch_embed_f32_scalar.cpp)
