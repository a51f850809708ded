#include "jobs/perception_bench.h"

#include <chrono>
#include <vector>

#include "jobs/kinds.h"
#include "jobs/models/perception_trainer.h"
#include "shared/rng.h"

namespace vabs::jobs {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// Runs `fn` (which processes `per_call` images) repeatedly for at least `seconds` after one
// warm-up call; images per second.
template <typename Fn>
double Throughput(double seconds, int per_call, Fn fn) {
  fn();
  int64_t images = 0;
  const auto start = Clock::now();
  do {
    fn();
    images += per_call;
  } while (Since(start) < seconds);
  return double(images) / Since(start);
}

}  // namespace

Result<PerceptionBenchRow> BenchPerception(const PerceptionBenchOptions& o) {
  if (o.threads < 1 || o.train_batch < 1 || o.infer_batch < 1 || !(o.seconds > 0)) {
    return Status::InvalidArgument("bench perception: threads, batches and seconds must be > 0");
  }
  SetComputeThreads(o.threads);
  PerceptionNetConfig config = DefaultPerceptionConfig(o.kind, proto::SIX, o.width, o.height);
  VABS_RETURN_IF_ERROR(CheckPerceptionConfig(config));
  // Random images and labels: the arithmetic does not depend on the content.
  Rng rng(7);
  const size_t px = static_cast<size_t>(o.width) * o.height;
  std::vector<PerceptionExample> data(64);
  for (auto& e : data) {
    e.rgb.resize(3 * px);
    e.seg.resize(px);
    for (auto& v : e.rgb) v = static_cast<uint8_t>(rng.Below(256));
    for (auto& v : e.seg) v = static_cast<uint8_t>(rng.Below(config.seg_classes + 1));
    if (config.detector) e.boxes.push_back({2, 10, 10, 40, 30, 1.0f});
  }
  std::vector<const uint8_t*> batch;
  for (int i = 0; i < o.infer_batch; ++i) batch.push_back(data[i % data.size()].rgb.data());
  PerceptionTrainOptions train;
  train.batch = o.train_batch;
  train.iterations = 1000000;
  VABS_ASSIGN_OR_RETURN(auto trainer, PerceptionTrainer::Create(config, train, data));

  PerceptionBenchRow row;
  row.threads = o.threads;
  int64_t it = 0;
  PerceptionStepPhases phases, warmup;
  bool warm = false;
  row.train_images_per_s = Throughput(o.seconds, o.train_batch, [&] {
    (void)trainer->Step(it++, warm ? &phases : &warmup);
    warm = true;
  });
  row.train_phases = phases;
  row.train_images = (it - 1) * o.train_batch;
  PerceptionModel& model = trainer->model();
  std::vector<std::vector<uint8_t>> out;
  Status st;
  row.infer_images_per_s_batched =
      Throughput(o.seconds, o.infer_batch, [&] {
        if (st.ok()) st = model.Abstract(batch, &out);
      });
  size_t k = 0;
  row.infer_images_per_s_single = Throughput(o.seconds, 1, [&] {
    if (st.ok()) st = model.Abstract({batch[k++ % batch.size()]}, &out);
  });
  VABS_RETURN_IF_ERROR(st);
  row.gflop_per_image = model.ForwardFlops() / 1e9;
  row.gflops_per_s = row.gflop_per_image * row.infer_images_per_s_batched;
  row.train_gflops_per_s = 3 * row.gflop_per_image * row.train_images_per_s;
  return row;
}

}  // namespace vabs::jobs
