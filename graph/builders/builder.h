#pragma once
// Graph builders: assemble the graph a model file describes from its hyper-parameters
// (`diffvla_pp.*` metadata). Every shape comes from the file; a file whose tensors disagree with its
// hyper-parameters is rejected with a message naming the tensor.
#include "graph/ir.h"
#include "weights/model_file.h"

namespace dvr {

// Dispatches on `diffvla_pp.graph` (e.g. "mlp").
Graph build_graph(const ModelFile& model);

// A stack of Linear(+ReLU) layers: input "x" [rows, input_dim] -> output "y" [rows, output_dim].
// Keys: diffvla_pp.mlp.{rows, input_dim, hidden_dims, output_dim}; tensors
// mlp.layers.<i>.{weight [out, in] gemm_f32_nr16, bias [out]}.
Graph build_mlp(const ModelFile& model);

// Adds a weight tensor after checking it against the shape the hyper-parameters imply.
int add_checked_weight(Graph& g, const ModelFile& model, const std::string& name, DType dtype,
                       const std::vector<int64_t>& shape, const std::string& layout = "row_major");

}  // namespace dvr
