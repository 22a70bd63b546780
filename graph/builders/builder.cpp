#include "graph/builders/builder.h"

#include "kernels/core/error.h"
#include "kernels/gemm/gemm_f32.h"

#include <cmath>
#include <cstdio>

namespace dvr {

namespace {

float checked_float(const ModelFile& model, const std::string& what, double v, double lo, double hi) {
  const float f = static_cast<float>(v);
  if (!std::isfinite(f) || !(f >= lo && f <= hi)) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "%s = %.9g is %s [%g, %g]", what.c_str(), static_cast<double>(f),
                  std::isfinite(f) ? "outside the plausible range" : "not finite as f32; the range is",
                  lo, hi);
    throw Error(model.path() + ": " + buf);
  }
  return f;
}

}  // namespace

float hyper_float(const ModelFile& model, const std::string& key, double lo, double hi) {
  return checked_float(model, key, model.get_float(key), lo, hi);
}

float hyper_float(const ModelFile& model, const std::string& key, double lo, double hi, double def) {
  return checked_float(model, key, model.get_float(key, def), lo, hi);
}

std::vector<float> hyper_floats(const ModelFile& model, const std::string& key, double lo,
                                double hi) {
  std::vector<float> out;
  const std::vector<double> v = model.get_float_array(key);
  for (size_t i = 0; i < v.size(); ++i)
    out.push_back(checked_float(model, key + "[" + std::to_string(i) + "]", v[i], lo, hi));
  return out;
}

int add_checked_weight(Graph& g, const ModelFile& model, const std::string& name, DType dtype,
                       const std::vector<int64_t>& shape, const std::string& layout) {
  const TensorInfo& info = model.expect_tensor(name, dtype, shape, layout);
  if (layout == "gemm_f32_nr16") {
    const uint64_t need = static_cast<uint64_t>(gemm_f32_packed_size(shape.at(1), shape.at(0))) * 4;
    if (info.nbytes != need)
      throw Error(model.path() + ": tensor '" + name + "' holds " + std::to_string(info.nbytes) +
                  " bytes; packed " + shape_str(shape) + " needs " + std::to_string(need));
  }
  return g.add_weight(info);
}

std::vector<float> packed_rows(const float* packed, int64_t K, int64_t N, int64_t k0, int64_t k1) {
  const int64_t panels = (N + kGemmNR - 1) / kGemmNR, rows = k1 - k0;
  std::vector<float> out(static_cast<size_t>(gemm_f32_packed_size(rows, N)));
  for (int64_t p = 0; p < panels; ++p)
    std::memcpy(out.data() + p * rows * kGemmNR, packed + (p * K + k0) * kGemmNR,
                static_cast<size_t>(rows * kGemmNR) * sizeof(float));
  return out;
}

Graph build_graph(const ModelFile& model, const BuildOptions& options) {
  const std::string& kind = model.get_string("diffvla_pp.graph");
  if (kind == "mlp") return build_mlp(model);
  if (kind == "diffvla_pp") return build_diffvla_pp(model, options);
  throw Error(model.path() + ": unknown graph kind '" + kind + "' in diffvla_pp.graph");
}

}  // namespace dvr
