#pragma once
// Every op family registers its definitions here; graph/ops.cpp calls each function once.
#include <vector>

#include "graph/ops.h"

namespace dvr {

void register_dense_ops(std::vector<OpDef>& ops);  // linear
void register_vision_ops(std::vector<OpDef>& ops);  // resize_normalize, conv2d, max_pool, ...
void register_tensor_ops(std::vector<OpDef>& ops);  // add, add_rows, channel_gate, concat, ...
void register_norm_ops(std::vector<OpDef>& ops);    // layer_norm, softmax
void register_attention_ops(std::vector<OpDef>& ops);  // mha, msda, msda_cameras, bev_sample, ...
void register_planning_ops(std::vector<OpDef>& ops);   // waypoint_pool, ..., choose_candidate
void register_llm_ops(std::vector<OpDef>& ops);  // quantize_q8, qlinear_*, rope, flash_attention, ...

}  // namespace dvr
