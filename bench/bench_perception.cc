// Prints one JSON line per thread count: training images/s (the job's own training step) with
// its time per phase, beside the same net and loop in PyTorch (bench/train_perception.py, run
// with the allocator settings of a vabs process and with Python's defaults), batched and
// one-at-a-time inference images/s, and the arithmetic rates from the network's counted FLOPs.
// The measurement lives in jobs/ (torch stays there).
#include "bench/bench_perception.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "bench/python_baseline.h"
#include "jobs/perception_bench.h"
#include "shared/exit_code.h"
#include "shared/command_line.h"

namespace vabs::bench {

namespace {

// The flags of `vabs bench perception`; `o.threads` is set per line.
struct PerceptionFlags {
  std::vector<int> threads = {1, 2};
  jobs::PerceptionBenchOptions o;
  bool json = true, no_python = false;
  int repeats = 1;
  std::string python = "/usr/bin/python3", script = FindBenchScript("train_perception.py");
};

void AddPerceptionFlags(CLI::App& app, PerceptionFlags& f) {
  jobs::PerceptionBenchOptions& o = f.o;
  app.option_defaults()->always_capture_default();
  app.add_option("--threads", f.threads, "torch thread counts, one line each")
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
  app.add_option("--repeats", f.repeats,
                 "alternating C++ / PyTorch runs per thread count (best kept)")
      ->check(CLI::Range(1, 100));
  app.add_option("--python", f.python, "interpreter with torch 1.13 (Debian's python3-torch)");
  app.add_option("--script", f.script, "the PyTorch baseline (bench/train_perception.py)");
  app.add_flag("--no-python", f.no_python, "measure the C++ side only");
  app.add_flag("--json", f.json, "(the output is always JSON lines)");
}

// The best of --repeats runs at one thread count: our row (by training images/s) and the
// baseline's images/s with a vabs process's allocator settings and with Python's defaults.
struct PerceptionRuns {
  jobs::PerceptionBenchRow row;
  double py = 0, py_default = 0;
};

// Returns -1 to go on with *runs filled, else the exit code (the error printed).
int RunPerceptionRepeats(const PerceptionFlags& f, int threads, PerceptionRuns* runs) {
  jobs::PerceptionBenchOptions o = f.o;
  o.threads = threads;
  Result<jobs::PerceptionBenchRow> row = Status::Internal("no run");
  for (int r = 0; r < f.repeats; ++r) {
    auto run = jobs::BenchPerception(o);
    if (!run.ok()) {
      std::fprintf(stderr, "vabs bench perception: %s\n", run.status().ToString().c_str());
      return ExitCodeOf(run.status());
    }
    if (!row.ok() || run->train_images_per_s > row->train_images_per_s) row = std::move(run);
    if (f.no_python) continue;
    const std::vector<std::string> args = {
        "--kind", o.kind, "--width", std::to_string(o.width), "--height",
        std::to_string(o.height), "--threads", std::to_string(threads), "--batch",
        std::to_string(o.train_batch), "--seconds", std::to_string(o.seconds)};
    for (bool matched : {true, false}) {
      auto result = RunPythonBaseline(f.python, f.script, args, threads,
                                      matched ? TensorAllocatorEnv() : std::vector<std::string>{});
      if (!result.ok()) {
        std::fprintf(stderr, "vabs bench perception: %s\n", result.status().ToString().c_str());
        return 1;
      }
      const double rate = result->at("images_per_s").get<double>();
      double& best = matched ? runs->py : runs->py_default;
      best = std::max(best, rate);
    }
  }
  runs->row = std::move(row).value();
  return -1;
}

// Milliseconds per trained image in each phase of the training step, and their sum.
nlohmann::json PhasesJson(const jobs::PerceptionBenchRow& row, const std::string& kind) {
  const jobs::PerceptionStepPhases& ph = row.train_phases;
  const double per = row.train_images > 0 ? 1e3 / double(row.train_images) : 0;
  auto ms = [&](double s) { return std::round(s * per * 1e3) / 1e3; };
  nlohmann::json phases = {{"augment", ms(ph.augment_s)},
                           {"assemble", ms(ph.assemble_s)},
                           {"encode", ms(ph.encode_s)},
                           {"segment", ms(ph.segment_s)},
                           {"seg_loss", ms(ph.seg_loss_s)},
                           {"backward", ms(ph.backward_s)},
                           {"optimizer", ms(ph.optimizer_s)},
                           {"total", ms(ph.Total())}};
  if (kind == "hybrid") {
    phases["targets"] = ms(ph.targets_s);
    phases["detect"] = ms(ph.detect_s);
    phases["det_loss"] = ms(ph.det_loss_s);
  }
  return phases;
}

nlohmann::json PerceptionJson(const PerceptionFlags& f, const PerceptionRuns& runs, int threads) {
  auto r1 = [](double v) { return std::round(v * 10) / 10; };
  auto r3 = [](double v) { return std::round(v * 1000) / 1000; };
  const jobs::PerceptionBenchOptions& o = f.o;
  const jobs::PerceptionBenchRow& row = runs.row;
  nlohmann::json j = {
      {"bench", "perception"},
      {"kind", o.kind},
      {"width", o.width},
      {"height", o.height},
      {"threads", threads},
      {"train_batch", o.train_batch},
      {"infer_batch", o.infer_batch},
      {"train_images_per_s", r1(row.train_images_per_s)},
      {"infer_images_per_s_batched", r1(row.infer_images_per_s_batched)},
      {"infer_images_per_s_single", r1(row.infer_images_per_s_single)},
      {"batched_speedup", r1(row.infer_images_per_s_batched / row.infer_images_per_s_single)},
      {"gflop_per_image", std::round(row.gflop_per_image * 1e4) / 1e4},
      {"gflops_per_s", r1(row.gflops_per_s)},
      {"train_gflops_per_s", r1(row.train_gflops_per_s)},
      {"train_ms_per_image", PhasesJson(row, o.kind)}};
  if (!f.no_python) {
    // ratio: against the baseline with the same allocator settings (the code's own speed);
    // ratio_default: against PyTorch as a Python process runs it by default.
    j["python_train_images_per_s"] = r1(runs.py);
    j["python_default_train_images_per_s"] = r1(runs.py_default);
    j["python_train_gflops_per_s"] = r1(3 * row.gflop_per_image * runs.py);
    j["ratio"] = r3(row.train_images_per_s / runs.py);
    j["ratio_default"] = r3(row.train_images_per_s / runs.py_default);
  }
  return j;
}

}  // namespace

int RunBenchPerception(int argc, char** argv) {
  CLI::App app{"Perception network throughput (train, batched and single inference), JSON lines"};
  PerceptionFlags f;
  AddPerceptionFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (!f.no_python && (f.script.empty() || !std::filesystem::exists(f.script))) {
    std::fprintf(stderr,
                 "vabs bench perception: the PyTorch baseline \"%s\" is missing; pass --script "
                 "bench/train_perception.py, or --no-python\n",
                 f.script.c_str());
    return 2;
  }
  for (int t : f.threads) {
    PerceptionRuns runs;
    if (int rc = RunPerceptionRepeats(f, t, &runs); rc >= 0) return rc;
    std::printf("%s\n", PerceptionJson(f, runs, t).dump().c_str());
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace vabs::bench
