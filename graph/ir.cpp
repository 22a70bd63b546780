#include "graph/ir.h"

#include "kernels/core/error.h"

namespace dvr {

const char* role_name(TensorRole r) {
  switch (r) {
    case TensorRole::input: return "input";
    case TensorRole::weight: return "weight";
    case TensorRole::constant: return "constant";
    case TensorRole::activation: return "activation";
    case TensorRole::output: return "output";
  }
  return "?";
}

int64_t Tensor::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

namespace {
const Attr& find_attr(const Node& n, const std::string& key, Attr::Kind kind) {
  auto it = n.attrs.find(key);
  if (it == n.attrs.end()) throw Error("node '" + n.name + "' (" + n.op + ") has no attribute '" + key + "'");
  if (it->second.kind != kind)
    throw Error("node '" + n.name + "' attribute '" + key + "' has the wrong kind");
  return it->second;
}
}  // namespace

int64_t Node::attr_i(const std::string& key) const { return find_attr(*this, key, Attr::Kind::i).i; }
double Node::attr_f(const std::string& key) const { return find_attr(*this, key, Attr::Kind::f).f; }
const std::string& Node::attr_s(const std::string& key) const {
  return find_attr(*this, key, Attr::Kind::s).s;
}
const std::vector<int64_t>& Node::attr_ints(const std::string& key) const {
  return find_attr(*this, key, Attr::Kind::ints).ints;
}
int64_t Node::attr_i(const std::string& key, int64_t def) const {
  return attrs.count(key) ? attr_i(key) : def;
}

int Graph::add_tensor(Tensor t) {
  if (by_name_.count(t.name)) throw Error("graph: tensor name '" + t.name + "' is used twice");
  const int id = static_cast<int>(tensors_.size());
  by_name_[t.name] = id;
  tensors_.push_back(std::move(t));
  return id;
}

int Graph::add_input(const std::string& name, DType dtype, std::vector<int64_t> shape) {
  Tensor t;
  t.name = name;
  t.dtype = dtype;
  t.shape = std::move(shape);
  t.role = TensorRole::input;
  t.category = "input";
  t.nbytes = dtype_size(dtype);
  for (int64_t d : t.shape) {
    if (d <= 0) throw Error("graph: input '" + name + "' has shape " + shape_str(t.shape));
    t.nbytes *= static_cast<uint64_t>(d);
  }
  return add_tensor(std::move(t));
}

int Graph::add_weight(const TensorInfo& info) {
  Tensor t;
  t.name = info.name;
  t.dtype = info.dtype;
  t.shape = info.shape;
  t.role = TensorRole::weight;
  t.layout = info.layout;
  t.category = "weight";
  t.nbytes = info.nbytes;
  t.data = info.data;
  return add_tensor(std::move(t));
}

int Graph::add_constant(const std::string& name, DType dtype, std::vector<int64_t> shape,
                        std::vector<unsigned char> bytes, const std::string& layout) {
  Tensor t;
  t.name = name;
  t.dtype = dtype;
  t.shape = std::move(shape);
  t.role = TensorRole::constant;
  t.layout = layout;
  t.category = "constant";
  t.nbytes = bytes.size();
  constant_bytes_.push_back(std::move(bytes));
  t.data = constant_bytes_.back().data();
  return add_tensor(std::move(t));
}

int Graph::add_node(const std::string& op, const std::string& name, std::vector<int> inputs,
                    std::map<std::string, Attr> attrs, int num_outputs) {
  for (int in : inputs) {
    if (in < 0 || in >= static_cast<int>(tensors_.size()))
      throw Error("graph: node '" + name + "' uses an undefined tensor");
  }
  Node n;
  n.name = name;
  n.op = op;
  n.inputs = std::move(inputs);
  n.attrs = std::move(attrs);
  for (int o = 0; o < num_outputs; ++o) {
    Tensor t;
    t.name = num_outputs == 1 ? name : name + ":" + std::to_string(o);
    n.outputs.push_back(add_tensor(std::move(t)));
  }
  nodes_.push_back(std::move(n));
  return nodes_.back().outputs.front();
}

void Graph::mark_output(int tensor_id, const std::string& name) {
  Tensor& t = tensor(tensor_id);
  if (t.role != TensorRole::activation)
    throw Error("graph: only a node's result can be an output ('" + t.name + "')");
  by_name_.erase(t.name);
  if (by_name_.count(name)) throw Error("graph: tensor name '" + name + "' is used twice");
  t.name = name;
  by_name_[name] = tensor_id;
  t.role = TensorRole::output;
  t.category = "output";
}

int Graph::find_tensor(const std::string& name) const {
  auto it = by_name_.find(name);
  return it == by_name_.end() ? -1 : it->second;
}

Attr attr_int(int64_t v) {
  Attr a;
  a.kind = Attr::Kind::i;
  a.i = v;
  return a;
}
Attr attr_float(double v) {
  Attr a;
  a.kind = Attr::Kind::f;
  a.f = v;
  return a;
}
Attr attr_str(const std::string& v) {
  Attr a;
  a.kind = Attr::Kind::s;
  a.s = v;
  return a;
}
Attr attr_ints(std::vector<int64_t> v) {
  Attr a;
  a.kind = Attr::Kind::ints;
  a.ints = std::move(v);
  return a;
}

std::string shape_str(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) s += "x";
    s += std::to_string(shape[i]);
  }
  return s + "]";
}

}  // namespace dvr
