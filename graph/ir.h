#pragma once
// The graph IR: typed tensors and nodes. Builders append nodes in execution order; passes
// (shape inference, memory planning) turn a Graph into an immutable Plan (graph/plan.h).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "weights/model_file.h"

namespace dvr {

enum class TensorRole : uint8_t {
  input,       // bound by the caller before each run; lives in the arena
  weight,      // memory-mapped from the model file, read only
  constant,    // computed once at compile time (calibration tables, ...), owned by the plan
  activation,  // intermediate; lives in the arena for its lifetime only
  output,      // read by the caller after a run; lives in the arena until the end
};

const char* role_name(TensorRole r);

struct Tensor {
  std::string name;
  DType dtype = DType::f32;
  std::vector<int64_t> shape;
  TensorRole role = TensorRole::activation;
  std::string layout = "row_major";
  std::string category = "activation";  // budget accounting: "activation", "kv", ...
  uint64_t nbytes = 0;                   // set at creation for weights/constants, else by shape inference
  const void* data = nullptr;            // weights and constants
  int64_t numel() const;
};

// A node attribute: an integer, a float, a string or a list of integers.
struct Attr {
  enum class Kind : uint8_t { i, f, s, ints } kind = Kind::i;
  int64_t i = 0;
  double f = 0;
  std::string s;
  std::vector<int64_t> ints;
};

struct Node {
  std::string name;
  std::string op;  // an op registered in graph/ops.h
  std::vector<int> inputs;
  std::vector<int> outputs;
  std::map<std::string, Attr> attrs;

  int64_t attr_i(const std::string& key) const;
  double attr_f(const std::string& key) const;
  const std::string& attr_s(const std::string& key) const;
  const std::vector<int64_t>& attr_ints(const std::string& key) const;
  int64_t attr_i(const std::string& key, int64_t def) const;
};

class Graph {
 public:
  int add_input(const std::string& name, DType dtype, std::vector<int64_t> shape);
  int add_weight(const TensorInfo& info);
  // A compile-time constant; the bytes are kept by the graph (and moved into the plan).
  int add_constant(const std::string& name, DType dtype, std::vector<int64_t> shape,
                   std::vector<unsigned char> bytes, const std::string& layout = "row_major");
  // Appends a node; its outputs are new activation tensors whose shapes shape inference sets.
  // Returns the node's first output.
  int add_node(const std::string& op, const std::string& name, std::vector<int> inputs,
               std::map<std::string, Attr> attrs = {}, int num_outputs = 1);
  void mark_output(int tensor, const std::string& name);

  const std::vector<Tensor>& tensors() const { return tensors_; }
  std::vector<Tensor>& tensors() { return tensors_; }
  const std::vector<Node>& nodes() const { return nodes_; }
  const Tensor& tensor(int id) const { return tensors_.at(static_cast<size_t>(id)); }
  Tensor& tensor(int id) { return tensors_.at(static_cast<size_t>(id)); }
  int find_tensor(const std::string& name) const;  // -1 when absent
  std::vector<std::vector<unsigned char>>& constant_bytes() { return constant_bytes_; }

 private:
  int add_tensor(Tensor t);
  std::vector<Tensor> tensors_;
  std::vector<Node> nodes_;
  std::map<std::string, int> by_name_;
  std::vector<std::vector<unsigned char>> constant_bytes_;
};

// Attribute constructors for builders.
Attr attr_int(int64_t v);
Attr attr_float(double v);
Attr attr_str(const std::string& v);
Attr attr_ints(std::vector<int64_t> v);

std::string shape_str(const std::vector<int64_t>& shape);

}  // namespace dvr
