// Prints one JSON line per thread count: training images/s (the job's own training step),
// batched and one-at-a-time inference images/s, and the arithmetic rate from the network's
// counted FLOPs. The measurement lives in jobs/ (torch stays there).
#include "bench/bench_perception.h"

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "jobs/perception_bench.h"

namespace vabs::bench {

int RunBenchPerception(int argc, char** argv) {
  CLI::App app{"Perception network throughput (train, batched and single inference), JSON lines"};
  std::vector<int> threads = {1, 2};
  jobs::PerceptionBenchOptions o;
  bool json = true;
  app.option_defaults()->always_capture_default();
  app.add_option("--threads", threads, "torch thread counts, one line each")
      ->check(CLI::Range(1, 256));
  app.add_option("--kind", o.kind, "standard or hybrid")
      ->check(CLI::IsMember({"standard", "hybrid"}));
  app.add_option("--width", o.width, "image width")->check(CLI::Range(16, 2048));
  app.add_option("--height", o.height, "image height")->check(CLI::Range(16, 2048));
  app.add_option("--train-batch", o.train_batch, "training batch (micro-batches of 8)")
      ->check(CLI::Range(1, 1024));
  app.add_option("--infer-batch", o.infer_batch, "batched inference batch")
      ->check(CLI::Range(1, 1024));
  app.add_option("--seconds", o.seconds, "seconds per measurement")
      ->check(CLI::Range(0.1, 3600.0));
  app.add_flag("--json", json, "(the output is always JSON lines)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  auto r1 = [](double v) { return std::round(v * 10) / 10; };
  for (int t : threads) {
    o.threads = t;
    auto row = jobs::BenchPerception(o);
    if (!row.ok()) {
      std::fprintf(stderr, "vabs bench perception: %s\n", row.status().ToString().c_str());
      return row.status().code() == StatusCode::kInvalidArgument ? 2 : 1;
    }
    // Milliseconds per trained image in each phase of the training step, and their sum.
    const jobs::PerceptionStepPhases& ph = row->train_phases;
    const double per = row->train_images > 0 ? 1e3 / double(row->train_images) : 0;
    auto ms = [&](double s) { return std::round(s * per * 1e3) / 1e3; };
    nlohmann::json phases = {{"augment", ms(ph.augment_s)},
                             {"assemble", ms(ph.assemble_s)},
                             {"encode", ms(ph.encode_s)},
                             {"segment", ms(ph.segment_s)},
                             {"seg_loss", ms(ph.seg_loss_s)},
                             {"backward", ms(ph.backward_s)},
                             {"optimizer", ms(ph.optimizer_s)},
                             {"total", ms(ph.Total())}};
    if (o.kind == "hybrid") {
      phases["targets"] = ms(ph.targets_s);
      phases["detect"] = ms(ph.detect_s);
      phases["det_loss"] = ms(ph.det_loss_s);
    }
    const nlohmann::json j = {
        {"bench", "perception"},
        {"kind", o.kind},
        {"width", o.width},
        {"height", o.height},
        {"threads", t},
        {"train_batch", o.train_batch},
        {"infer_batch", o.infer_batch},
        {"train_images_per_s", r1(row->train_images_per_s)},
        {"infer_images_per_s_batched", r1(row->infer_images_per_s_batched)},
        {"infer_images_per_s_single", r1(row->infer_images_per_s_single)},
        {"batched_speedup", r1(row->infer_images_per_s_batched / row->infer_images_per_s_single)},
        {"gflop_per_image", std::round(row->gflop_per_image * 1e4) / 1e4},
        {"gflops_per_s", r1(row->gflops_per_s)},
        {"train_gflops_per_s", r1(row->train_gflops_per_s)},
        {"train_ms_per_image", phases}};
    std::printf("%s\n", j.dump().c_str());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace vabs::bench
