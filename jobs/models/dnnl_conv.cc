#include "jobs/models/dnnl_conv.h"

#include <oneapi/dnnl/dnnl.hpp>

#include <cstdint>
#include <map>
#include <mutex>
#include <tuple>
#include <unordered_map>
#include <vector>

namespace vabs::jobs {
namespace {

using dt = dnnl::memory::data_type;
using tag = dnnl::memory::format_tag;

const dnnl::engine& CpuEngine() {
  static const dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

// One stream and one scratchpad per calling thread: a primitive may then run on several
// threads at once (its scratchpad is the caller's, not the primitive's).
dnnl::stream& ThreadStream() {
  thread_local dnnl::stream stream(CpuEngine());
  return stream;
}

std::vector<uint8_t>& ThreadScratchpad() {
  thread_local std::vector<uint8_t> scratchpad;
  return scratchpad;
}

}  // namespace

// The primitive for one input shape, and the weights in the layout it wants.
struct DnnlConvPlan {
  dnnl::convolution_forward primitive;
  dnnl::memory::desc src, dst, scratchpad;
  dnnl::memory weights, bias;  // bias: none when the convolution has none
};

struct DnnlConv::Impl {
  std::vector<float> weight, bias;  // oihw; empty bias: none
  mutable std::mutex mutex;
  mutable std::map<std::tuple<int, int, int>, std::shared_ptr<const DnnlConvPlan>> plans;
  // The weights in each layout a plan has asked for (one, as a rule, whatever the batch).
  mutable std::vector<dnnl::memory> layouts;
};

DnnlConv::DnnlConv(const Shape& shape, const float* weight, const float* bias, After after)
    : shape_(shape), after_(after), impl_(std::make_unique<Impl>()) {
  const size_t count = static_cast<size_t>(shape.out) * shape.in * shape.kernel_h * shape.kernel_w;
  impl_->weight.assign(weight, weight + count);
  if (bias != nullptr) impl_->bias.assign(bias, bias + shape.out);
}

DnnlConv::~DnnlConv() = default;

int DnnlConv::OutHeight(int height) const {
  return (height + 2 * shape_.pad_h - shape_.kernel_h) / shape_.stride_h + 1;
}

int DnnlConv::OutWidth(int width) const {
  return (width + 2 * shape_.pad_w - shape_.kernel_w) / shape_.stride_w + 1;
}

void DnnlConv::Run(const float* x, int n, int height, int width, float* y) const {
  const auto key = std::make_tuple(n, height, width);
  std::shared_ptr<const DnnlConvPlan> plan;
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    auto it = impl_->plans.find(key);
    if (it != impl_->plans.end()) plan = it->second;
  }
  const auto& engine = CpuEngine();
  auto& stream = ThreadStream();
  if (!plan) {
    const Shape& s = shape_;
    auto made = std::make_shared<DnnlConvPlan>();
    made->src = dnnl::memory::desc({n, s.in, height, width}, dt::f32, tag::nhwc);
    made->dst = dnnl::memory::desc({n, s.out, OutHeight(height), OutWidth(width)}, dt::f32,
                                   tag::nhwc);
    const dnnl::memory::desc weights_any({s.out, s.in, s.kernel_h, s.kernel_w}, dt::f32,
                                         tag::any);
    const dnnl::memory::desc bias =
        impl_->bias.empty() ? dnnl::memory::desc() : dnnl::memory::desc({s.out}, dt::f32, tag::a);
    const dnnl::convolution_forward::desc desc(
        dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct, made->src,
        weights_any, bias, made->dst, {s.stride_h, s.stride_w}, {s.pad_h, s.pad_w},
        {s.pad_h, s.pad_w});
    dnnl::post_ops ops;
    if (after_ == After::kAddRelu) ops.append_sum(1.f);
    if (after_ != After::kNothing) ops.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0, 0);
    dnnl::primitive_attr attr;
    attr.set_post_ops(ops);
    attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    const dnnl::convolution_forward::primitive_desc pd(desc, attr, engine);
    made->primitive = dnnl::convolution_forward(pd);
    made->scratchpad = pd.scratchpad_desc();
    std::lock_guard<std::mutex> lock(impl_->mutex);
    for (const auto& m : impl_->layouts) {
      if (m.get_desc() == pd.weights_desc()) made->weights = m;
    }
    if (!made->weights) {
      made->weights = dnnl::memory(pd.weights_desc(), engine);
      dnnl::memory plain({{s.out, s.in, s.kernel_h, s.kernel_w}, dt::f32, tag::oihw}, engine,
                         impl_->weight.data());
      dnnl::reorder(plain, made->weights).execute(stream, plain, made->weights);
      stream.wait();
      impl_->layouts.push_back(made->weights);
    }
    if (!impl_->bias.empty()) made->bias = dnnl::memory(bias, engine, impl_->bias.data());
    plan = impl_->plans.emplace(key, std::move(made)).first->second;
  }
  auto& scratch = ThreadScratchpad();
  if (scratch.size() < plan->scratchpad.get_size()) scratch.resize(plan->scratchpad.get_size());
  std::unordered_map<int, dnnl::memory> args = {
      {DNNL_ARG_SRC, dnnl::memory(plan->src, engine, const_cast<float*>(x))},
      {DNNL_ARG_WEIGHTS, plan->weights},
      {DNNL_ARG_DST, dnnl::memory(plan->dst, engine, y)},
      {DNNL_ARG_SCRATCHPAD, dnnl::memory(plan->scratchpad, engine, scratch.data())}};
  if (plan->bias) args.emplace(DNNL_ARG_BIAS, plan->bias);
  plan->primitive.execute(stream, args);
  stream.wait();
}

}  // namespace vabs::jobs
