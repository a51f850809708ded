#include "jobs/models/perception_trainer.h"

#include <algorithm>
#include <cmath>

#include "jobs/dataset/annotation.h"
#include "jobs/models/perception_net.h"
#include "jobs/models/photometric.h"
#include "jobs/models/torch_util.h"
#include "shared/rng.h"

namespace vabs::jobs {
namespace {

namespace F = torch::nn::functional;

// How one example is shown in one iteration: mirrored or not, and its photometric draw.
struct Augment {
  bool flip = false;
  Photometric photometric = IdentityPhotometric();
};

Augment DrawAugment(Rng& rng) {
  Augment a;
  a.flip = rng.Bernoulli(0.5);
  a.photometric = DrawPhotometric(rng);
  return a;
}

}  // namespace

struct PerceptionTrainer::State {
  PerceptionNetConfig config;
  PerceptionTrainOptions options;
  std::vector<PerceptionExample> data;
  PerceptionNet net{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer;
  std::unique_ptr<PerceptionModel> model;

  // The network input and targets of examples[idx[from..from+n)] under `augments`.
  struct Batch {
    torch::Tensor x;        // [n, 3, H, W] channels-last
    torch::Tensor seg;      // [n, H, W] int64, S = outside
    DetectionTargets det;
  };
  Batch MakeBatch(const std::vector<const PerceptionExample*>& ex,
                  const std::vector<Augment>& augments) const {
    const int w = config.width, h = config.height;
    const int64_t n = static_cast<int64_t>(ex.size());
    const int outside = config.seg_classes;
    Batch b;
    auto x = torch::empty({n, h, w, 3});             // [n, H, W, 3]
    auto seg = torch::empty({n, h, w}, torch::kInt64);  // [n, H, W]
    std::vector<std::vector<SampleBox>> boxes(static_cast<size_t>(n));
    std::vector<float> scratch(static_cast<size_t>(3) * w * h);
    for (int64_t i = 0; i < n; ++i) {
      const PerceptionExample& e = *ex[i];
      const Augment& a = augments[i];
      ApplyPhotometric(a.photometric, e.rgb.data(), w, h, a.flip, x[i].data_ptr<float>(),
                       scratch.data());
      int64_t* sp = seg[i].data_ptr<int64_t>();
      for (int yy = 0; yy < h; ++yy) {
        for (int xx = 0; xx < w; ++xx) {
          const uint8_t t = e.seg[yy * w + (a.flip ? w - 1 - xx : xx)];
          sp[yy * w + xx] = t < outside ? t : outside;
        }
      }
      for (SampleBox bx : e.boxes) {
        if (a.flip) {
          const uint16_t x0 = static_cast<uint16_t>(w - bx.x1);
          bx.x1 = static_cast<uint16_t>(w - bx.x0);
          bx.x0 = x0;
        }
        boxes[static_cast<size_t>(i)].push_back(bx);
      }
    }
    b.x = x.permute({0, 3, 1, 2});  // channels-last strides
    b.seg = seg;
    if (config.detector) b.det = MakeDetectionTargets(boxes, w, h);
    return b;
  }

  torch::Tensor LossOf(const Batch& b) {
    const auto out = net->forward(b.x);
    auto loss = F::cross_entropy(out.seg, b.seg);
    if (config.detector) loss = loss + DetectionLoss(out, b.det);
    return loss;
  }
};

PerceptionTrainer::PerceptionTrainer(std::unique_ptr<State> state) : s_(std::move(state)) {}
PerceptionTrainer::~PerceptionTrainer() = default;

Result<std::unique_ptr<PerceptionTrainer>> PerceptionTrainer::Create(
    const PerceptionNetConfig& config, const PerceptionTrainOptions& options,
    std::vector<PerceptionExample> data) {
  VABS_RETURN_IF_ERROR(CheckPerceptionConfig(config));
  if (options.iterations < 1 || options.batch < 1 || options.micro_batch < 1 ||
      !(options.learning_rate > 0)) {
    return Status::InvalidArgument(
        "perception training needs iterations, batch, micro-batch and learning rate > 0");
  }
  if (data.empty()) return Status::InvalidArgument("perception training has no images");
  const size_t px = static_cast<size_t>(config.width) * config.height;
  for (size_t i = 0; i < data.size(); ++i) {
    if (data[i].rgb.size() != 3 * px || data[i].seg.size() != px) {
      return Status::InvalidArgument("perception training image " + std::to_string(i) +
                                     " is not " + std::to_string(config.width) + "×" +
                                     std::to_string(config.height) + " with labels");
    }
  }
  auto s = std::make_unique<State>();
  s->config = config;
  s->options = options;
  s->data = std::move(data);
  torch::manual_seed(options.seed);
  s->net = PerceptionNet(config);
  ToChannelsLast(*s->net);
  s->optimizer = std::make_unique<torch::optim::Adam>(
      s->net->parameters(), torch::optim::AdamOptions(options.learning_rate));
  s->model = WrapPerceptionNet(s->net);
  return std::unique_ptr<PerceptionTrainer>(new PerceptionTrainer(std::move(s)));
}

double PerceptionTrainer::LearningRate(int64_t it) const {
  const double base = s_->options.learning_rate;
  const int64_t total = s_->options.iterations;
  const int64_t warmup = std::min<int64_t>(50, total / 10);
  if (it < warmup) return base * double(it + 1) / double(warmup + 1);
  const double t = double(it - warmup) / double(std::max<int64_t>(1, total - warmup));
  return base * (0.05 + 0.95 * 0.5 * (1 + std::cos(M_PI * std::min(1.0, t))));
}

double PerceptionTrainer::Step(int64_t iteration) {
  State& s = *s_;
  s.net->train();
  SetLearningRate(*s.optimizer, LearningRate(iteration));
  Rng rng(DeriveSeed(s.options.seed, static_cast<uint64_t>(iteration)));
  const int batch = s.options.batch;
  std::vector<const PerceptionExample*> chosen(static_cast<size_t>(batch));
  std::vector<Augment> augments(static_cast<size_t>(batch));
  for (int i = 0; i < batch; ++i) {
    chosen[i] = &s.data[rng.Below(s.data.size())];
    if (s.options.augment) augments[i] = DrawAugment(rng);
  }
  s.optimizer->zero_grad();
  double total = 0;
  for (int from = 0; from < batch; from += s.options.micro_batch) {
    const int n = std::min(s.options.micro_batch, batch - from);
    const std::vector<const PerceptionExample*> ex(chosen.begin() + from,
                                                   chosen.begin() + from + n);
    const std::vector<Augment> aug(augments.begin() + from, augments.begin() + from + n);
    const auto b = s.MakeBatch(ex, aug);
    const auto loss = s.LossOf(b) * (double(n) / batch);
    loss.backward();
    total += loss.item<double>();
  }
  if (std::isfinite(total)) s.optimizer->step();
  return total;
}

double PerceptionTrainer::Loss(const std::vector<PerceptionExample>& examples) {
  State& s = *s_;
  if (examples.empty()) return 0;
  torch::NoGradGuard no_grad;
  s.net->eval();
  double total = 0;
  constexpr size_t kChunk = 16;
  for (size_t from = 0; from < examples.size(); from += kChunk) {
    std::vector<const PerceptionExample*> ex;
    for (size_t i = from; i < std::min(examples.size(), from + kChunk); ++i) ex.push_back(&examples[i]);
    const auto b = s.MakeBatch(ex, std::vector<Augment>(ex.size()));
    total += s.LossOf(b).item<double>() * double(ex.size());
  }
  return total / double(examples.size());
}

PerceptionModel& PerceptionTrainer::model() { return *s_->model; }
std::string PerceptionTrainer::WeightsBytes() { return SaveModuleBytes(*s_->net); }
double PerceptionTrainer::ForwardFlops() const { return s_->net->ForwardFlops(); }
const PerceptionNetConfig& PerceptionTrainer::config() const { return s_->config; }
int64_t PerceptionTrainer::num_examples() const { return static_cast<int64_t>(s_->data.size()); }

}  // namespace vabs::jobs
