#include "graph/builders/builder.h"
#include "kernels/core/error.h"

namespace dvr {

Graph build_mlp(const ModelFile& model) {
  const int64_t rows = model.get_int("diffvla_pp.mlp.rows");
  const int64_t input_dim = model.get_int("diffvla_pp.mlp.input_dim");
  const int64_t output_dim = model.get_int("diffvla_pp.mlp.output_dim");
  const std::vector<int64_t> hidden = model.get_int_array("diffvla_pp.mlp.hidden_dims");
  auto positive = [&](int64_t v, const char* key) {
    if (v <= 0 || v > (int64_t{1} << 24))
      throw Error(model.path() + ": " + key + " = " + std::to_string(v) + " is out of range");
  };
  positive(rows, "diffvla_pp.mlp.rows");
  positive(input_dim, "diffvla_pp.mlp.input_dim");
  positive(output_dim, "diffvla_pp.mlp.output_dim");
  for (int64_t h : hidden) positive(h, "diffvla_pp.mlp.hidden_dims[]");

  Graph g;
  int x = g.add_input("x", DType::f32, {rows, input_dim});
  std::vector<int64_t> dims = {input_dim};
  dims.insert(dims.end(), hidden.begin(), hidden.end());
  dims.push_back(output_dim);
  for (size_t i = 0; i + 1 < dims.size(); ++i) {
    const std::string p = "mlp.layers." + std::to_string(i);
    const int w = add_checked_weight(g, model, p + ".weight", DType::f32, {dims[i + 1], dims[i]},
                                     "gemm_f32_nr16");
    const int b = add_checked_weight(g, model, p + ".bias", DType::f32, {dims[i + 1]});
    const bool last = i + 2 == dims.size();
    x = g.add_node("linear", p, {x, w, b}, {{"act", attr_str(last ? "none" : "relu")}});
  }
  g.mark_output(x, "y");
  return g;
}

}  // namespace dvr
