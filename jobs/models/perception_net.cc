#include "jobs/models/perception_net.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "jobs/dataset/annotation.h"
#include "jobs/models/basic_block.h"

namespace vabs::jobs {
namespace {

namespace nn = torch::nn;
namespace F = torch::nn::functional;

int ConvOut(int n, int k, int s, int p) { return (n + 2 * p - k) / s + 1; }

nn::Conv2d Conv(int in, int out, int k, int stride = 1, bool bias = false) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, k).stride(stride).padding(k / 2).bias(bias));
}

torch::Tensor Upsample(const torch::Tensor& x, const torch::Tensor& like) {
  return F::interpolate(x, F::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{like.size(2), like.size(3)})
                               .mode(torch::kNearest));
}

}  // namespace

namespace {

// Spatial sizes per stride level (0 = the image), for the FLOP count.
struct Levels {
  int h[5], w[5];
  explicit Levels(const PerceptionNetConfig& c) {
    h[0] = c.height;
    w[0] = c.width;
    for (int i = 1; i < 5; ++i) {
      h[i] = ConvOut(h[i - 1], 3, 2, 1);
      w[i] = ConvOut(w[i - 1], 3, 2, 1);
    }
  }
};

// Builds an encoder and its decoder down to stride 4 (and stride 2 if `stride2`), registered on
// `owner` under fixed names; adds their FLOPs to *flops.
FpnParts BuildFpn(nn::Module& owner, const PerceptionNetConfig& config, const std::vector<int>& w,
                  int d, bool stride2, double* flops) {
  const int d2 = std::max(2, d / 2);
  const Levels levels(config);
  auto count = [&](int in, int out, int k, int level) {
    *flops += 2.0 * in * out * k * k * levels.h[level] * levels.w[level];
  };
  FpnParts f;
  f.stem = nn::Sequential(Conv(3, w[0], 3, 2), nn::BatchNorm2d(w[0]), nn::ReLU());
  count(3, w[0], 3, 1);
  for (int b = 0; b < config.blocks[0]; ++b) {
    f.stem->push_back(BasicBlock(w[0], w[0], 1));
    count(w[0], w[0], 3, 1);
    count(w[0], w[0], 3, 1);
  }
  owner.register_module("stem", f.stem);
  f.stages = owner.register_module("stages", nn::ModuleList());
  for (int s = 1; s < 4; ++s) {
    nn::Sequential stage;
    int in = w[s - 1];
    for (int b = 0; b < std::max(1, config.blocks[s]); ++b) {
      const int stride = b == 0 ? 2 : 1;
      stage->push_back(BasicBlock(in, w[s], stride));
      count(in, w[s], 3, s + 1);
      count(w[s], w[s], 3, s + 1);
      if (stride != 1 || in != w[s]) count(in, w[s], 1, s + 1);
      in = w[s];
    }
    f.stages->push_back(stage);
  }
  f.lateral = owner.register_module("lateral", nn::ModuleList());
  for (int s = 1; s < 4; ++s) {
    f.lateral->push_back(Conv(w[s], d, 1, 1, true));
    count(w[s], d, 1, s + 1);
  }
  f.smooth4 = owner.register_module("smooth4",
                                    nn::Sequential(Conv(d, d, 3), nn::BatchNorm2d(d), nn::ReLU()));
  count(d, d, 3, 2);
  if (!stride2) return f;
  // Stride 2: the stem's features (thin lane markings live here) plus the reduced stride-4 map.
  f.lateral2 = owner.register_module("lateral2", nn::Sequential(Conv(w[0], d2, 1, 1, true)));
  count(w[0], d2, 1, 1);
  f.smooth2 = owner.register_module(
      "smooth2", nn::Sequential(Conv(d2, d2, 3), nn::BatchNorm2d(d2), nn::ReLU()));
  count(d, d2, 1, 2);  // the reduction below, folded into smooth2's input
  count(d2, d2, 3, 1);
  f.reduce4 = owner.register_module("reduce4", Conv(d, d2, 1, 1, true));
  return f;
}

nn::Sequential Stage(const FpnParts& f, int s) {
  return nn::Sequential(std::dynamic_pointer_cast<nn::SequentialImpl>(f.stages->ptr(s)));
}

// The stem's output (stride 2) and the decoder's stride-4 map; `run` runs a Sequential or a
// convolution.
template <typename RunModule>
std::pair<torch::Tensor, torch::Tensor> RunFpn(FpnParts& f, const torch::Tensor& x,
                                               const RunModule& run) {
  const auto lateral = [&](int s) {
    return nn::Conv2d(std::dynamic_pointer_cast<nn::Conv2dImpl>(f.lateral->ptr(s)));
  };
  const auto c0 = run(f.stem, x);                                     // [B, w0, H/2, W/2]
  const auto c1 = run(Stage(f, 0), c0);                               // [B, w1, H/4, W/4]
  const auto c2 = run(Stage(f, 1), c1);                               // [B, w2, H/8, W/8]
  const auto c3 = run(Stage(f, 2), c2);                               // [B, w3, H/16, W/16]
  auto p = run(lateral(2), c3);                                       // [B, D, H/16, W/16]
  p = run(lateral(1), c2) + Upsample(p, c2);                          // [B, D, H/8, W/8]
  p = run(lateral(0), c1) + Upsample(p, c1);                          // [B, D, H/4, W/4]
  return {c0, run(f.smooth4, p)};                                     // f4: [B, D, H/4, W/4]
}

using Folded = std::function<torch::Tensor(const torch::Tensor&)>;

// Every Sequential and convolution of `f` that RunFpn and Encode run, folded into *out.
void FoldFpn(const FpnParts& f, std::map<const nn::Module*, Folded>* out) {
  std::vector<nn::Sequential> all = {f.stem, Stage(f, 0), Stage(f, 1), Stage(f, 2), f.smooth4};
  if (f.lateral2) all.push_back(f.lateral2);
  if (f.smooth2) all.push_back(f.smooth2);
  for (const auto& s : all) out->emplace(s.get(), FoldedSequence(s));
  std::vector<const nn::Conv2dImpl*> convs;
  for (const auto& l : *f.lateral) convs.push_back(l->as<nn::Conv2d>());
  if (f.reduce4) convs.push_back(f.reduce4.get());
  for (const auto* c : convs) out->emplace(c, FoldedConv(*c, nullptr));
}

}  // namespace

PerceptionNetImpl::PerceptionNetImpl(const PerceptionNetConfig& config) : config_(config) {
  const int d = config.decoder_channels, d2 = std::max(2, d / 2);
  const Levels levels(config);
  auto count = [&](int in, int out, int k, int level) {
    flops_ += 2.0 * in * out * k * k * levels.h[level] * levels.w[level];
  };
  seg_ = BuildFpn(*this, config, config.widths, d, /*stride2=*/true, &flops_);
  classifier_ = register_module("classifier", Conv(d2, config.seg_classes + 1, 1, 1, true));
  count(d2, config.seg_classes + 1, 1, 1);
  if (config.detector) {
    int dd = d;  // the heads' input channels
    if (config.detector_encoder) {
      dd = config.detector_decoder_channels;
      det_encoder_ = register_module("detector_encoder", std::make_shared<nn::Module>());
      det_ =
          BuildFpn(*det_encoder_, config, config.detector_widths, dd, /*stride2=*/false, &flops_);
    }
    auto out = Conv(dd, kDetectorClasses + 4, 1, 1, true);
    // Heatmap prior of 0.1 (CenterNet): the loss starts small on an empty map.
    torch::NoGradGuard no_grad;
    out->bias.slice(0, 0, kDetectorClasses).fill_(-2.19);
    det_head_ =
        register_module("det_head", nn::Sequential(Conv(dd, dd, 3, 1, true), nn::ReLU(), out));
    count(dd, dd, 3, 2);
    count(dd, kDetectorClasses + 4, 1, 2);
  }
}

PerceptionNetOutput PerceptionNetImpl::forward(const torch::Tensor& x) {
  const PerceptionFeatures features = Encode(x);
  PerceptionNetOutput out;
  out.seg = Segment(features, x.size(2), x.size(3), /*contiguous=*/false);
  if (det_head_) Detect(features, &out);
  return out;
}

torch::Tensor PerceptionNetImpl::Run(const nn::Sequential& sequence,
                                     const torch::Tensor& x) const {
  if (folded_) return folded_->at(sequence.get())(x);
  nn::Sequential s = sequence;
  return s->forward(x);
}

torch::Tensor PerceptionNetImpl::Run(const nn::Conv2d& conv, const torch::Tensor& x) const {
  if (folded_) return folded_->at(conv.get())(x);
  nn::Conv2d c = conv;
  return c->forward(x);
}

void PerceptionNetImpl::FoldForInference() {
  auto folded = std::make_shared<std::map<const nn::Module*, Folded>>();
  FoldFpn(seg_, folded.get());
  if (det_encoder_) FoldFpn(det_, folded.get());
  folded->emplace(classifier_.get(), FoldedConv(*classifier_, nullptr));
  if (det_head_) folded->emplace(det_head_.get(), FoldedSequence(det_head_));
  folded_ = std::move(folded);
}

PerceptionFeatures PerceptionNetImpl::Encode(const torch::Tensor& x) {
  const auto run = [this](const auto& module, const torch::Tensor& in) { return Run(module, in); };
  const auto [c0, f4] = RunFpn(seg_, x, run);
  PerceptionFeatures f;
  f.f2 = Run(seg_.smooth2, Run(seg_.lateral2, c0) + Upsample(Run(seg_.reduce4, f4), c0));
  if (det_encoder_) {
    f.det4 = RunFpn(det_, x, run).second;
  } else if (det_head_) {
    f.det4 = f4;
  }
  return f;
}

torch::Tensor PerceptionNetImpl::Segment(const PerceptionFeatures& features, int64_t height,
                                         int64_t width, bool contiguous) {
  auto logits = Run(classifier_, features.f2);
  if (contiguous) logits = logits.contiguous();
  return F::interpolate(logits, F::InterpolateFuncOptions()
                                    .size(std::vector<int64_t>{height, width})
                                    .mode(torch::kBilinear)
                                    .align_corners(false));  // [B, S+1, H, W]
}

void PerceptionNetImpl::Detect(const PerceptionFeatures& features, PerceptionNetOutput* out) {
  const auto det = Run(det_head_, features.det4);  // [B, 4+4, H/4, W/4]
  out->heat = det.slice(1, 0, kDetectorClasses);
  out->size = det.slice(1, kDetectorClasses, kDetectorClasses + 2);
  out->offset = det.slice(1, kDetectorClasses + 2, kDetectorClasses + 4);
}

void ToChannelsLast(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& w : module.parameters()) {
    if (w.dim() == 4) w.set_data(w.data().contiguous(torch::MemoryFormat::ChannelsLast));
  }
}

torch::Tensor ImagesToInput(const std::vector<const uint8_t*>& rgb, int width, int height) {
  const int64_t n = static_cast<int64_t>(rgb.size());
  auto bytes = torch::empty({n, height, width, 3}, torch::kUInt8);  // [B, H, W, 3]
  const size_t image_bytes = static_cast<size_t>(width) * height * 3;
  for (int64_t i = 0; i < n; ++i) {
    std::memcpy(bytes.data_ptr<uint8_t>() + i * image_bytes, rgb[i], image_bytes);
  }
  // Permuting an NHWC buffer gives NCHW sizes with channels-last strides: no copy.
  return (bytes.to(torch::kFloat32).mul_(1.0f / 255.0f).sub_(0.5f)).permute({0, 3, 1, 2});
}

torch::Tensor SegToLabels(const torch::Tensor& seg_logits) {
  const int64_t outside = seg_logits.size(1) - 1;
  auto ids = seg_logits.argmax(1);  // [B, H, W] int64
  ids = torch::where(ids == outside, torch::full_like(ids, kOutsideClassSet), ids);
  return ids.to(torch::kUInt8).contiguous();
}

std::vector<Detection> DecodeDetections(const PerceptionNetOutput& out, int64_t image,
                                        float min_score, int max_boxes, int width, int height) {
  std::vector<Detection> dets;
  const auto heat = torch::sigmoid(out.heat[image]);  // [4, h, w]
  const auto peaks =
      F::max_pool2d(heat.unsqueeze(0), F::MaxPool2dFuncOptions(3).stride(1).padding(1)).squeeze(0);
  const auto keep = (heat == peaks).logical_and(heat >= min_score);
  const auto idx = keep.nonzero();  // [N, 3] c, y, x
  const auto h = heat.contiguous(), size = out.size[image].contiguous(),
             off = out.offset[image].contiguous();
  const auto ha = h.accessor<float, 3>();
  const auto sa = size.accessor<float, 3>();
  const auto oa = off.accessor<float, 3>();
  const auto ia = idx.accessor<int64_t, 2>();
  for (int64_t i = 0; i < idx.size(0); ++i) {
    const int64_t c = ia[i][0], y = ia[i][1], x = ia[i][2];
    const float cx = (x + oa[0][y][x]) * kDetectorStride;
    const float cy = (y + oa[1][y][x]) * kDetectorStride;
    const float bw = std::max(0.0f, sa[0][y][x]) * kDetectorStride;
    const float bh = std::max(0.0f, sa[1][y][x]) * kDetectorStride;
    Detection d;
    d.class_id = static_cast<uint8_t>(kFirstThingId + c);
    d.score = ha[c][y][x];
    d.x0 = std::clamp(cx - bw / 2, 0.0f, float(width));
    d.x1 = std::clamp(cx + bw / 2, 0.0f, float(width));
    d.y0 = std::clamp(cy - bh / 2, 0.0f, float(height));
    d.y1 = std::clamp(cy + bh / 2, 0.0f, float(height));
    dets.push_back(d);
  }
  std::stable_sort(dets.begin(), dets.end(),
                   [](const Detection& a, const Detection& b) { return a.score > b.score; });
  if (static_cast<int>(dets.size()) > max_boxes) dets.resize(static_cast<size_t>(max_boxes));
  return dets;
}

namespace {

// CenterNet's Gaussian radius: the largest centre shift keeping IoU ≥ 0.7 with the truth box.
double GaussianRadius(double h, double w, double min_overlap = 0.7) {
  const double b1 = h + w, c1 = w * h * (1 - min_overlap) / (1 + min_overlap);
  const double r1 = (b1 + std::sqrt(b1 * b1 - 4 * c1)) / 2;
  const double b2 = 2 * (h + w), c2 = (1 - min_overlap) * w * h;
  const double r2 = (b2 + std::sqrt(b2 * b2 - 16 * c2)) / 2;
  const double a3 = 4 * min_overlap, b3 = -2 * min_overlap * (h + w),
               c3 = (min_overlap - 1) * w * h;
  const double r3 = (b3 + std::sqrt(b3 * b3 - 4 * a3 * c3)) / 2;
  return std::min({r1, r2, r3});
}

}  // namespace

DetectionTargets MakeDetectionTargets(const std::vector<std::vector<SampleBox>>& boxes, int width,
                                      int height) {
  const int gh = ConvOut(ConvOut(height, 3, 2, 1), 3, 2, 1);
  const int gw = ConvOut(ConvOut(width, 3, 2, 1), 3, 2, 1);
  const int64_t n = static_cast<int64_t>(boxes.size());
  DetectionTargets t;
  t.heat = torch::zeros({n, kDetectorClasses, gh, gw});
  t.size = torch::zeros({n, 2, gh, gw});
  t.offset = torch::zeros({n, 2, gh, gw});
  t.mask = torch::zeros({n, 1, gh, gw});
  auto heat = t.heat.accessor<float, 4>();
  auto size = t.size.accessor<float, 4>();
  auto off = t.offset.accessor<float, 4>();
  auto mask = t.mask.accessor<float, 4>();
  for (int64_t b = 0; b < n; ++b) {
    for (const SampleBox& box : boxes[b]) {
      const int c = box.class_id - kFirstThingId;
      if (c < 0 || c >= kDetectorClasses) continue;
      const double bw = double(box.x1 - box.x0) / kDetectorStride;
      const double bh = double(box.y1 - box.y0) / kDetectorStride;
      const double cx = 0.5 * (box.x0 + box.x1) / kDetectorStride;
      const double cy = 0.5 * (box.y0 + box.y1) / kDetectorStride;
      const int ix = std::clamp(static_cast<int>(cx), 0, gw - 1);
      const int iy = std::clamp(static_cast<int>(cy), 0, gh - 1);
      const int r = std::max(0, static_cast<int>(GaussianRadius(bh, bw)));
      const double sigma = (2 * r + 1) / 6.0;
      for (int y = std::max(0, iy - r); y <= std::min(gh - 1, iy + r); ++y) {
        for (int x = std::max(0, ix - r); x <= std::min(gw - 1, ix + r); ++x) {
          const double g =
              std::exp(-((x - ix) * (x - ix) + (y - iy) * (y - iy)) / (2 * sigma * sigma));
          heat[b][c][y][x] = std::max(heat[b][c][y][x], static_cast<float>(g));
        }
      }
      heat[b][c][iy][ix] = 1.0f;
      size[b][0][iy][ix] = static_cast<float>(bw);
      size[b][1][iy][ix] = static_cast<float>(bh);
      off[b][0][iy][ix] = static_cast<float>(cx - ix);
      off[b][1][iy][ix] = static_cast<float>(cy - iy);
      mask[b][0][iy][ix] = 1.0f;
    }
  }
  return t;
}

torch::Tensor DetectionLoss(const PerceptionNetOutput& out, const DetectionTargets& t) {
  const auto p = torch::sigmoid(out.heat).clamp(1e-4, 1 - 1e-4);
  const auto pos = t.heat.eq(1.0f).to(torch::kFloat32);
  const auto neg_weight = torch::pow(1 - t.heat, 4);
  const auto pos_loss = (torch::log(p) * torch::pow(1 - p, 2) * pos).sum();
  const auto neg_loss = (torch::log(1 - p) * torch::pow(p, 2) * neg_weight * (1 - pos)).sum();
  const auto centres = pos.sum().clamp_min(1.0);
  const auto focal = -(pos_loss + neg_loss) / centres;
  const auto m = t.mask;
  const auto msum = m.sum().clamp_min(1.0);
  const auto size_loss = ((out.size - t.size).abs() * m).sum() / msum;
  const auto offset_loss = ((out.offset - t.offset).abs() * m).sum() / msum;
  return focal + 0.1 * size_loss + offset_loss;
}

}  // namespace vabs::jobs
