#pragma once
// Every op family registers its definitions here; graph/ops.cpp calls each function once.
#include <vector>

#include "graph/ops.h"

namespace dvr {

void register_dense_ops(std::vector<OpDef>& ops);  // linear

}  // namespace dvr
