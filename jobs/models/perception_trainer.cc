#include "jobs/models/perception_trainer.h"

#include <algorithm>
#include <chrono>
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

// Adds the seconds since the last call (or construction) to the given phase; a no-op without
// a phase record.
class PhaseClock {
 public:
  explicit PhaseClock(PerceptionStepPhases* phases) : phases_(phases) {}
  void Add(double PerceptionStepPhases::*phase) {
    if (!phases_) return;
    const auto now = std::chrono::steady_clock::now();
    phases_->*phase += std::chrono::duration<double>(now - last_).count();
    last_ = now;
  }

 private:
  PerceptionStepPhases* phases_;
  std::chrono::steady_clock::time_point last_ = std::chrono::steady_clock::now();
};

Augment DrawAugment(Rng& rng) {
  Augment a;
  a.flip = rng.Bernoulli(0.5);
  a.photometric = DrawTrainingLook(rng);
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
                  const std::vector<Augment>& augments, PhaseClock& clock) const {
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
      clock.Add(&PerceptionStepPhases::assemble_s);
      ApplyPhotometric(a.photometric, e.rgb.data(), w, h, a.flip, x[i].data_ptr<float>(),
                       scratch.data());
      clock.Add(&PerceptionStepPhases::augment_s);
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
    clock.Add(&PerceptionStepPhases::assemble_s);
    if (config.detector) {
      b.det = MakeDetectionTargets(boxes, w, h);
      clock.Add(&PerceptionStepPhases::targets_s);
    }
    return b;
  }

  torch::Tensor LossOf(const Batch& b, PhaseClock& clock) {
    const PerceptionFeatures features = net->Encode(b.x);
    clock.Add(&PerceptionStepPhases::encode_s);
    PerceptionNetOutput out;
    out.seg = net->Segment(features, b.x.size(2), b.x.size(3), /*contiguous=*/true);
    clock.Add(&PerceptionStepPhases::segment_s);
    auto loss = F::cross_entropy(out.seg, b.seg);
    clock.Add(&PerceptionStepPhases::seg_loss_s);
    if (config.detector) {
      net->Detect(features, &out);
      clock.Add(&PerceptionStepPhases::detect_s);
      loss = loss + DetectionLoss(out, b.det);
      clock.Add(&PerceptionStepPhases::det_loss_s);
    }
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

double PerceptionTrainer::Step(int64_t iteration, PerceptionStepPhases* phases) {
  State& s = *s_;
  PhaseClock clock(phases);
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
  clock.Add(&PerceptionStepPhases::optimizer_s);
  double total = 0;
  for (int from = 0; from < batch; from += s.options.micro_batch) {
    const int n = std::min(s.options.micro_batch, batch - from);
    const std::vector<const PerceptionExample*> ex(chosen.begin() + from,
                                                   chosen.begin() + from + n);
    const std::vector<Augment> aug(augments.begin() + from, augments.begin() + from + n);
    const auto b = s.MakeBatch(ex, aug, clock);
    const auto loss = s.LossOf(b, clock) * (double(n) / batch);
    loss.backward();
    total += loss.item<double>();
    clock.Add(&PerceptionStepPhases::backward_s);
  }
  if (std::isfinite(total)) s.optimizer->step();
  clock.Add(&PerceptionStepPhases::optimizer_s);
  return total;
}

double PerceptionTrainer::Loss(const std::vector<PerceptionExample>& examples) {
  State& s = *s_;
  if (examples.empty()) return 0;
  torch::NoGradGuard no_grad;
  s.net->eval();
  double total = 0;
  PhaseClock clock(nullptr);
  constexpr size_t kChunk = 16;
  for (size_t from = 0; from < examples.size(); from += kChunk) {
    std::vector<const PerceptionExample*> ex;
    for (size_t i = from; i < std::min(examples.size(), from + kChunk); ++i) ex.push_back(&examples[i]);
    const auto b = s.MakeBatch(ex, std::vector<Augment>(ex.size()), clock);
    total += s.LossOf(b, clock).item<double>() * double(ex.size());
  }
  return total / double(examples.size());
}

PerceptionModel& PerceptionTrainer::model() { return *s_->model; }
std::string PerceptionTrainer::WeightsBytes() { return SaveModuleBytes(*s_->net); }
double PerceptionTrainer::ForwardFlops() const { return s_->net->ForwardFlops(); }
const PerceptionNetConfig& PerceptionTrainer::config() const { return s_->config; }
int64_t PerceptionTrainer::num_examples() const { return static_cast<int64_t>(s_->data.size()); }

}  // namespace vabs::jobs
