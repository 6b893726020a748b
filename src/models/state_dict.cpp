#include "codetalker/models/state_dict.h"

#include <torch/torch.h>

#include <cstring>
#include <map>
#include <sstream>

#include "codetalker/io/checkpoint.h"
#include "codetalker/io/error.h"

namespace codetalker {

namespace {

torch::ScalarType scalar_type(io::DType t) {
  switch (t) {
    case io::DType::Bool: return torch::kBool;
    case io::DType::U8: return torch::kUInt8;
    case io::DType::I8: return torch::kInt8;
    case io::DType::I16: return torch::kInt16;
    case io::DType::I32: return torch::kInt32;
    case io::DType::I64: return torch::kInt64;
    case io::DType::F16: return torch::kHalf;
    case io::DType::BF16: return torch::kBFloat16;
    case io::DType::F32: return torch::kFloat;
    case io::DType::F64: return torch::kDouble;
    default: throw Error(std::string("no LibTorch dtype for ") + io::dtype_name(t));
  }
}

io::DType array_dtype(torch::ScalarType t) {
  switch (t) {
    case torch::kBool: return io::DType::Bool;
    case torch::kUInt8: return io::DType::U8;
    case torch::kInt8: return io::DType::I8;
    case torch::kInt16: return io::DType::I16;
    case torch::kInt32: return io::DType::I32;
    case torch::kInt64: return io::DType::I64;
    case torch::kHalf: return io::DType::F16;
    case torch::kBFloat16: return io::DType::BF16;
    case torch::kFloat: return io::DType::F32;
    case torch::kDouble: return io::DType::F64;
    default: throw Error(std::string("unsupported tensor dtype ") + c10::toString(t));
  }
}

std::string shape_str(at::IntArrayRef s) {
  std::ostringstream os;
  os << '(';
  for (size_t i = 0; i < s.size(); ++i) os << (i ? ", " : "") << s[i];
  if (s.size() == 1) os << ',';
  os << ')';
  return os.str();
}

void collect(const torch::nn::Module& m, const std::string& prefix,
             std::vector<std::pair<std::string, torch::Tensor>>& out) {
  for (const auto& p : m.named_parameters(/*recurse=*/false)) out.emplace_back(prefix + p.key(), p.value());
  for (const auto& b : m.named_buffers(/*recurse=*/false))
    if (b.value().defined()) out.emplace_back(prefix + b.key(), b.value());
  for (const auto& c : m.named_children()) collect(*c.value(), prefix + c.key() + ".", out);
}

bool starts_with(const std::string& s, const std::string& p) { return s.compare(0, p.size(), p) == 0; }

}  // namespace

namespace {

// The array's elements in place (read only; `a` must outlive the view).
torch::Tensor view_of(const io::Array& a) {
  auto opts = torch::TensorOptions().dtype(scalar_type(a.dtype));
  if (a.numel() == 0) return torch::empty(a.shape, opts);
  return torch::from_blob(const_cast<uint8_t*>(a.bytes()), a.shape, a.strides, opts);
}

// A tensor owning a reference to the array's buffer (no copy).
torch::Tensor sharing(const io::Array& a) {
  auto keep = std::make_shared<std::shared_ptr<const uint8_t>>(a.data);
  return torch::from_blob(
      const_cast<uint8_t*>(a.bytes()), a.shape, a.strides, [keep](void*) mutable { keep.reset(); },
      torch::TensorOptions().dtype(scalar_type(a.dtype)));
}

bool can_share(const io::Array& a, const torch::Tensor& dst) {
  return a.numel() > 0 && a.data && dst.device().is_cpu() && dst.is_contiguous() &&
         scalar_type(a.dtype) == dst.scalar_type() && a.is_contiguous() &&
         reinterpret_cast<uintptr_t>(a.bytes()) % 64 == 0;
}

}  // namespace

torch::Tensor to_tensor(const io::Array& a) { return view_of(a).clone(at::MemoryFormat::Contiguous); }

io::Array from_tensor(const torch::Tensor& t) {
  auto c = t.detach().to(torch::kCPU).contiguous();
  io::Array a = io::Array::zeros(array_dtype(c.scalar_type()), c.sizes().vec());
  if (a.nbytes()) std::memcpy(a.mutable_bytes(), c.data_ptr(), a.nbytes());
  return a;
}

std::vector<std::pair<std::string, torch::Tensor>> module_state(const torch::nn::Module& m) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  collect(m, "", out);
  return out;
}

NamedArrays state_dict(const torch::nn::Module& m, const std::string& prefix) {
  NamedArrays out;
  for (auto& kv : module_state(m)) out.emplace_back(prefix + kv.first, from_tensor(kv.second));
  return out;
}

void load_state_dict(torch::nn::Module& m, const NamedArrays& arrays, const std::string& source,
                     const LoadOptions& opts) {
  std::map<std::string, const io::Array*> given;
  for (const auto& kv : arrays) {
    if (!starts_with(kv.first, opts.prefix)) continue;
    given[kv.first.substr(opts.prefix.size())] = &kv.second;
  }
  torch::NoGradGuard no_grad;
  auto state = module_state(m);
  std::map<std::string, bool> used;
  for (auto& kv : state) {
    auto it = given.find(kv.first);
    if (it == given.end()) {
      bool ignorable = !opts.strict;
      for (const auto& ip : opts.ignore_prefixes) ignorable |= starts_with(kv.first, ip);
      if (!ignorable) throw FormatError(source, "missing key '" + opts.prefix + kv.first + "' (model expects shape " +
                                                    shape_str(kv.second.sizes()) + ")");
      continue;
    }
    const io::Array& a = *it->second;
    if (a.shape != kv.second.sizes().vec())
      throw FormatError(source, "shape mismatch for '" + opts.prefix + kv.first + "': checkpoint " + a.shape_str() +
                                    ", model " + shape_str(kv.second.sizes()) +
                                    " (a checkpoint of another dataset variant or config?)");
    if (!io::dtype_is_float(a.dtype) && kv.second.is_floating_point())
      throw FormatError(source, "dtype mismatch for '" + opts.prefix + kv.first + "': checkpoint " +
                                    io::dtype_name(a.dtype) + ", model floating point");
    if (opts.share_buffers && can_share(a, kv.second)) kv.second.set_data(sharing(a));
    else kv.second.copy_(view_of(a));  // converts the dtype
    used[kv.first] = true;
  }
  if (opts.strict)
    for (const auto& kv : given)
      if (!used.count(kv.first))
        throw FormatError(source, "unexpected key '" + opts.prefix + kv.first + "' (not in the model)");
}

}  // namespace codetalker

namespace codetalker {

NamedArrays read_state_dict_file(const std::string& path) { return io::read_checkpoint(path); }

void write_state_dict_file(const std::string& path, const NamedArrays& arrays, const std::string& wrap_key) {
  io::write_checkpoint(path, arrays, wrap_key);
}

}  // namespace codetalker
