// `vabs bench train` / `vabs bench eval`. Both build their data with the real jobs (COLLECT on
// Town01, then ABSTRACT; for a Standard or Hybrid eval also the perception set and
// TRAIN_PERCEPTION) in a temporary store, so what is timed is what a study runs: the
// TRAIN_POLICY job (its own samples_per_s metric: the training loop with its validations, data
// loading and model building excluded) and jobs::RunClosedLoop.
#include "bench/bench_learning.h"

#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "bench/python_baseline.h"
#include "jobs/compute_threads.h"
#include "jobs/dataset/shard.h"
#include "jobs/evaluation.h"
#include "jobs/job.h"
#include "jobs/models/perception.h"
#include "jobs/policy.h"
#include "shared/exit_code.h"
#include "sim/nocrash.h"
#include "shared/command_line.h"

namespace vabs::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int Fail(const char* bench, const Status& s) {
  std::fprintf(stderr, "vabs bench %s: %s\n", bench, s.ToString().c_str());
  return ExitCodeOf(s);
}

double ProcessCpuS() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// Rounded to `unit` (a power of ten), printed without binary noise.
double Round(double v, double unit) {
  const double scale = std::round(1.0 / unit);
  return unit >= 1 ? std::round(v / unit) * unit : std::round(v * scale) / scale;
}

// A temporary artifact store, removed on exit unless kept.
class Store {
 public:
  explicit Store(std::string keep_dir) {
    if (!keep_dir.empty()) {
      root_ = std::move(keep_dir);
      keep_ = true;
    } else {
      root_ = (fs::temp_directory_path() / ("vabs_bench_" + std::to_string(getpid()))).string();
    }
    fs::create_directories(root_);
  }
  ~Store() {
    std::error_code ec;
    if (!keep_) fs::remove_all(root_, ec);
  }
  const std::string& root() const { return root_; }

  // Runs one job with its output folder <root>/<key>; a failed result becomes a Status.
  Result<proto::JobResult> Run(const proto::JobSpec& spec, int threads) const {
    jobs::JobContext context;
    context.store_root = root_;
    context.output_dir = root_ + "/" + spec.key();
    context.threads = threads;
    std::error_code ec;
    fs::remove_all(context.output_dir, ec);
    fs::create_directories(context.output_dir);
    VABS_ASSIGN_OR_RETURN(proto::JobResult r, jobs::RunJob(spec, context));
    if (!r.ok()) return Status::Internal("job " + spec.key() + " failed: " + r.error());
    return r;
  }

 private:
  std::string root_;
  bool keep_ = false;
};

double Metric(const proto::JobResult& r, const std::string& name) {
  for (const auto& m : r.metrics()) {
    if (m.name() == name) return m.value();
  }
  return std::nan("");
}

Status CheckClasses(int classes) {
  if (classes == 5 || classes == 6 || classes == 7 || classes == 14) return Status::Ok();
  return Status::InvalidArgument("--classes " + std::to_string(classes) +
                                 " is not a class set; use 5, 6, 7 or 14");
}

// The variant --variant names: "priv" and "std" with `classes` classes, "hybrid" (always SIX),
// with every perception image labelled and the quick study's polygon error.
proto::Variant VariantOf(const std::string& name, int classes, int labelled_images) {
  proto::Variant v;
  const auto set = static_cast<proto::ClassSet>(classes);
  if (name == "std") {
    v.set_name("std" + std::to_string(classes));
    v.mutable_standard()->set_classes(set);
    v.mutable_standard()->set_labelled_images(labelled_images);
  } else if (name == "hybrid") {
    v.set_name("hybrid");
    v.mutable_hybrid()->set_labelled_images(labelled_images);
    v.mutable_hybrid()->set_label_error_px(4);
  } else {
    v.set_name("priv" + std::to_string(classes));
    v.mutable_privileged()->set_classes(set);
  }
  return v;
}

// The policy dataset of `variant`, built as a study plans it (coordinator/study_plan.cc): the
// expert's control set (Town01, weather 1) at width×height, then its abstraction. Standard and
// Hybrid first collect a perception set at the same size (perception and policy see the same
// camera) and train the perception model on it, `perception` iterations and batch; the
// abstraction runs that model on the control set. Keys "collect", "collect_perception",
// "perception" and "abstract".
Status BuildDataset(const Store& store, const proto::Variant& variant, int frames, int width,
                    int height, const proto::PerceptionSpec& perception) {
  auto collect = [&](const std::string& key, uint64_t seed, int n, bool perception_set) {
    proto::JobSpec job;
    job.set_kind(proto::COLLECT);
    job.set_seed(seed);
    job.set_key(key);
    auto* c = job.mutable_collect();
    c->set_town("Town01");
    c->add_weathers(1);
    c->set_frames(n);
    c->set_perception(perception_set);
    c->set_image_width(width);
    c->set_image_height(height);
    return store.Run(job, 1).status();
  };
  VABS_RETURN_IF_ERROR(collect("collect", 7, frames, false));

  proto::JobSpec abstract;
  abstract.set_kind(proto::ABSTRACT);
  abstract.set_seed(1);
  abstract.set_key("abstract");
  *abstract.mutable_abstract()->mutable_variant() = variant;
  abstract.add_input_keys("collect");
  if (variant.has_standard() || variant.has_hybrid()) {
    const int images = variant.has_standard() ? variant.standard().labelled_images()
                                              : variant.hybrid().labelled_images();
    VABS_RETURN_IF_ERROR(collect("collect_perception", 8, images, true));
    proto::JobSpec train;
    train.set_kind(proto::TRAIN_PERCEPTION);
    train.set_seed(3);
    train.set_key("perception");
    *train.mutable_train_perception()->mutable_variant() = variant;
    *train.mutable_train_perception()->mutable_perception() = perception;
    train.mutable_train_perception()->set_training_seed(3);
    train.add_input_keys("collect_perception");
    VABS_RETURN_IF_ERROR(store.Run(train, 1).status());
    abstract.add_input_keys("perception");
  }
  return store.Run(abstract, 1).status();
}

proto::JobSpec TrainSpec(const std::string& key, const proto::Variant& variant, int iterations,
                         int batch) {
  proto::JobSpec spec;
  spec.set_kind(proto::TRAIN_POLICY);
  spec.set_seed(11);
  spec.set_key(key);
  auto* p = spec.mutable_train_policy();
  *p->mutable_variant() = variant;
  p->mutable_policy()->set_backbone("resnet_small");
  p->mutable_policy()->set_iterations(iterations);
  p->mutable_policy()->set_batch(batch);
  spec.add_input_keys("abstract");
  return spec;
}

// The abstraction dataset as the raw file bench/train_cilrs.py reads (layout in its docstring),
// split as the trainer splits it: episodes with index % 10 == 9 are the validation samples.
Status ExportRaw(const std::string& dataset_dir, const std::string& out_path, int classes,
                 int64_t* n_train_out) {
  VABS_ASSIGN_OR_RETURN(jobs::DatasetReader reader, jobs::DatasetReader::Open(dataset_dir));
  std::vector<jobs::Sample> train, val;
  for (int i = 0; i < reader.num_shards(); ++i) {
    VABS_ASSIGN_OR_RETURN(auto samples, reader.ReadShard(i));
    for (auto& s : samples) (s.episode % 10 != 9 ? train : val).push_back(std::move(s));
  }
  const int w = reader.format().width, h = reader.format().height;
  std::ofstream out(out_path, std::ios::binary);
  auto put = [&](const void* p, size_t n) { out.write(static_cast<const char*>(p), n); };
  put("VABSRAW1", 8);
  const int32_t header[5] = {static_cast<int32_t>(train.size()), static_cast<int32_t>(val.size()),
                             w, h, classes};
  put(header, sizeof header);
  std::vector<const jobs::Sample*> all;
  for (const auto& s : train) all.push_back(&s);
  for (const auto& s : val) all.push_back(&s);
  for (const auto* s : all) {
    if (s->labels.size() != static_cast<size_t>(w) * h) {
      return Status::Corruption(dataset_dir + ": a sample without its label map");
    }
    put(s->labels.data(), s->labels.size());
  }
  for (const auto* s : all) put(&s->speed_mps, 4);
  for (const auto* s : all) put(&s->command, 1);
  for (const auto* s : all) {
    const float c[3] = {s->steer, s->throttle, s->brake};
    put(c, sizeof c);
  }
  if (!out.flush()) return Status::Unavailable("cannot write " + out_path);
  *n_train_out = static_cast<int64_t>(train.size());
  return Status::Ok();
}

// Runs bench/train_cilrs.py on the exported raw dataset.
Result<nlohmann::json> RunPython(const std::string& python, const std::string& script,
                                 const std::string& data, int threads, int iterations, int batch) {
  return RunPythonBaseline(python, script,
                           {"--data", data, "--threads", std::to_string(threads), "--iterations",
                            std::to_string(iterations), "--batch", std::to_string(batch)},
                           threads);
}


// The flags of `vabs bench train`.
struct TrainFlags {
  std::vector<int> threads = {1, 2};
  int iterations = 30, width = 100, height = 44, classes = 6, frames = 400, repeats = 2;
  std::string python = "/usr/bin/python3", script = FindBenchScript("train_cilrs.py"), keep;
  bool json = true;
};
// The batch of every training iteration, ours and the baseline's.
constexpr int kTrainBatch = 120;

void AddTrainFlags(CLI::App& app, TrainFlags& f) {
  app.add_option("--threads", f.threads, "torch intra-op threads; one line per value")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--iterations", f.iterations, "training iterations of batch 120 per run")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  app.add_option("--width", f.width, "image width")
      ->capture_default_str()
      ->check(CLI::Range(16, 2048));
  app.add_option("--height", f.height, "image height")
      ->capture_default_str()
      ->check(CLI::Range(16, 2048));
  app.add_option("--classes", f.classes, "privileged class set: 5, 6, 7 or 14")
      ->capture_default_str()
      ->check(CLI::IsMember({5, 6, 7, 14}));
  app.add_option("--frames", f.frames, "frames of the collected control set (at least one batch)")
      ->capture_default_str()
      ->check(CLI::Range(120, 100000000));
  app.add_option("--repeats", f.repeats,
                 "alternating C++ / Python runs per thread count (best kept)")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  app.add_option("--python", f.python, "interpreter with torch 1.13 (Debian's python3-torch)")
      ->capture_default_str();
  app.add_option("--script", f.script, "the PyTorch baseline (bench/train_cilrs.py)");
  app.add_option("--keep", f.keep, "build the store in this folder and keep it");
  app.add_flag("--json", f.json, "(the output is always JSON lines)");
}

Status CheckTrainFlags(const TrainFlags& f) {
  VABS_RETURN_IF_ERROR(CheckClasses(f.classes));
  if (f.threads.empty() || *std::min_element(f.threads.begin(), f.threads.end()) < 1 ||
      f.iterations < 1 || f.repeats < 1 || f.frames < kTrainBatch) {
    return Status::InvalidArgument(
        "--threads must be >= 1, --iterations and --repeats >= 1, --frames >= 120 (one batch)");
  }
  if (f.script.empty() || !fs::exists(f.script)) {
    return Status::NotFound("the PyTorch baseline \"" + f.script +
                            "\" is missing; pass --script bench/train_cilrs.py");
  }
  if (access(f.python.c_str(), X_OK) != 0) {
    return Status::NotFound(f.python +
                            " is not an executable; install python3-torch (Debian) or pass "
                            "--python");
  }
  return Status::Ok();
}

// The trainer's input building alone (FillPolicyInput, the one-hot fill of MakeBatch): CPU ms
// per batch of 120, to set beside the CPU ms of a whole iteration.
Result<double> FillInputCpuMs(const Store& store, const TrainFlags& f) {
  VABS_ASSIGN_OR_RETURN(auto reader,
                        jobs::DatasetReader::Open(store.root() + "/abstract/abstraction"));
  VABS_ASSIGN_OR_RETURN(auto samples, reader.ReadShard(0));
  jobs::PolicyAbstraction a;
  a.kind = "privileged";
  a.classes = static_cast<proto::ClassSet>(f.classes);
  std::vector<float> buffer(static_cast<size_t>(f.width) * f.height * f.classes);
  const int rounds = 5;
  const double c0 = ProcessCpuS();
  for (int k = 0; k < rounds * kTrainBatch; ++k) {
    const auto& s = samples[k % samples.size()];
    jobs::FillPolicyInput(a, s.labels.data(), f.width, f.height, buffer.data());
  }
  return (ProcessCpuS() - c0) * 1e3 / rounds;
}

// The --repeats runs at one thread count, alternating ours and the baseline: samples/s by
// wall clock and by CPU time of each run.
struct TrainRuns {
  std::vector<double> cpp, python, cpp_cpu, python_cpu;
  double gflop_forward = 0;  // per sample, from the job's metrics
};

Result<TrainRuns> RunTrainRepeats(const Store& store, const proto::Variant& variant,
                                  const std::string& raw, const TrainFlags& f, int threads) {
  TrainRuns runs;
  for (int r = 0; r < f.repeats; ++r) {
    const double c0 = ProcessCpuS();
    auto result = store.Run(TrainSpec("train", variant, f.iterations, kTrainBatch), threads);
    const double cpu_s = ProcessCpuS() - c0;
    VABS_RETURN_IF_ERROR(result.status());
    runs.cpp.push_back(Metric(*result, "samples_per_s"));
    runs.cpp_cpu.push_back(double(f.iterations) * kTrainBatch / cpu_s);
    runs.gflop_forward = Metric(*result, "gflop_per_sample_forward");

    VABS_ASSIGN_OR_RETURN(auto py,
                          RunPython(f.python, f.script, raw, threads, f.iterations, kTrainBatch));
    runs.python.push_back(py.at("samples_per_s").get<double>());
    runs.python_cpu.push_back(double(f.iterations) * kTrainBatch / py.at("cpu_s").get<double>());
  }
  return runs;
}

// The bench's JSON line for one thread count: the best run of each side.
nlohmann::json TrainJson(const TrainFlags& f, const TrainRuns& runs, int threads, double fill_ms,
                         int64_t n_train) {
  auto best = [](const std::vector<double>& v) { return *std::max_element(v.begin(), v.end()); };
  const double best_cpp = best(runs.cpp), best_py = best(runs.python);
  const double best_cpp_cpu = best(runs.cpp_cpu), best_py_cpu = best(runs.python_cpu);
  auto rounded = [](std::vector<double> v) {
    for (double& x : v) x = Round(x, 0.1);
    return v;
  };
  return {{"bench", "train"},
          {"cpp_samples_per_s", Round(best_cpp, 0.1)},
          {"python_samples_per_s", Round(best_py, 0.1)},
          {"ratio", Round(best_cpp / best_py, 0.001)},
          {"gflops_per_s", Round(3 * runs.gflop_forward * best_cpp, 0.01)},
          {"gflop_per_sample_forward", Round(runs.gflop_forward, 1e-5)},
          {"cpp_samples_per_cpu_s", Round(best_cpp_cpu, 0.1)},
          {"python_samples_per_cpu_s", Round(best_py_cpu, 0.1)},
          {"cpu_ratio", Round(best_cpp_cpu / best_py_cpu, 0.001)},
          {"cpp_cpu_ms_per_iteration", Round(kTrainBatch * 1e3 / best_cpp_cpu, 0.1)},
          {"fill_input_cpu_ms_per_iteration", Round(fill_ms, 0.01)},
          {"cpp_runs", rounded(runs.cpp)},
          {"python_runs", rounded(runs.python)},
          {"threads", threads},
          {"width", f.width},
          {"height", f.height},
          {"classes", f.classes},
          {"batch", kTrainBatch},
          {"micro_batch", 30},
          {"iterations", f.iterations},
          {"train_samples", n_train},
          {"backbone", "resnet_small"}};
}

// The flags of `vabs bench eval`.
struct EvalFlags {
  int episodes = 25, max_steps = 300, threads = 1, width = 100, height = 44, classes = 6;
  int train_iterations = 40, frames = 400, perception_iterations = 30;
  uint64_t eval_seed = 5;
  std::string town = "Town02", density_name = "regular", variant_name = "priv", model, keep;
  std::vector<int> weathers = {10, 14};
  bool json = true;
};
// The perception model trained for a std or hybrid policy: labelled images and batch.
constexpr int kEvalPerceptionImages = 48, kEvalPerceptionBatch = 8;

void AddEvalFlags(CLI::App& app, EvalFlags& f) {
  app.add_option("--episodes", f.episodes,
                 "episodes: NoCrash routes 0..24, then the next weather (at most 25 per weather)")
      ->capture_default_str()
      ->check(CLI::Range(1, 375));
  app.add_option("--max-steps", f.max_steps,
                 "steps after which an episode ends as a timeout (0: the NoCrash time limit)")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000000));
  app.add_option("--threads", f.threads, "torch intra-op threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  app.add_option("--town", f.town, "Town01 or Town02")->capture_default_str();
  app.add_option("--density", f.density_name, "empty, regular or dense")->capture_default_str();
  app.add_option("--weathers", f.weathers, "test weathers, 25 routes each")
      ->capture_default_str()
      ->check(CLI::Range(0, 14));
  app.add_option("--seed", f.eval_seed, "evaluation seed")->capture_default_str();
  app.add_option("--model", f.model,
                 "a trained policy.ckpt in a store, its perception model beside it (default: "
                 "train one briefly here)");
  app.add_option("--variant", f.variant_name,
                 "abstraction of the policy trained here: priv (privileged), std (Standard: "
                 "perception in the loop) or hybrid (Hybrid: perception in the loop)")
      ->capture_default_str()
      ->check(CLI::IsMember({"priv", "std", "hybrid"}));
  app.add_option("--width", f.width, "image width of the policy (and its perception) trained here")
      ->capture_default_str()
      ->check(CLI::Range(16, 2048));
  app.add_option("--height", f.height,
                 "image height of the policy (and its perception) trained here")
      ->capture_default_str()
      ->check(CLI::Range(16, 2048));
  app.add_option("--classes", f.classes, "class set of the priv or std policy trained here")
      ->capture_default_str()
      ->check(CLI::IsMember({5, 6, 7, 14}));
  app.add_option("--train-iterations", f.train_iterations, "iterations of the policy's training")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  app.add_option("--perception-iterations", f.perception_iterations,
                 "iterations (batch 8, 48 labelled images) of the std or hybrid perception "
                 "trained here")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
  app.add_option("--keep", f.keep, "build the store in this folder and keep it");
  app.add_flag("--json", f.json, "(the output is always one JSON line)");
}

Status CheckEvalFlags(const EvalFlags& f) {
  VABS_RETURN_IF_ERROR(CheckClasses(f.classes));
  if (f.episodes < 1 || f.episodes > sim::kNoCrashRoutes * static_cast<int>(f.weathers.size()) ||
      f.max_steps < 0 || f.threads < 1 || f.train_iterations < 1 ||
      f.perception_iterations < 1) {
    return Status::InvalidArgument(
        "--episodes must be 1.." + std::to_string(sim::kNoCrashRoutes * f.weathers.size()) +
        " (25 routes per --weathers entry), --max-steps >= 0 (0: the NoCrash time limit), "
        "--threads, --train-iterations and --perception-iterations >= 1");
  }
  return Status::Ok();
}

// The policy under test: its checkpoint, the store its perception model is named in, and a
// line describing it.
struct PolicyUnderTest {
  std::string model, store_root, desc;
};

// --model, or (without it) a policy of --variant trained briefly in `store`.
Result<PolicyUnderTest> PreparePolicy(const Store& store, const EvalFlags& f) {
  PolicyUnderTest p;
  if (!f.model.empty()) {
    p.model = p.desc = f.model;
    // A policy names its perception model relative to its store: <store>/<key>/policy.ckpt.
    p.store_root = fs::path(f.model).parent_path().parent_path().string();
    return p;
  }
  const auto t0 = Clock::now();
  const proto::Variant variant = VariantOf(f.variant_name, f.classes, kEvalPerceptionImages);
  proto::PerceptionSpec perception;
  perception.set_iterations(f.perception_iterations);
  perception.set_batch(kEvalPerceptionBatch);
  VABS_RETURN_IF_ERROR(BuildDataset(store, variant, f.frames, f.width, f.height, perception));
  VABS_RETURN_IF_ERROR(
      store.Run(TrainSpec("policy", variant, f.train_iterations, 120), f.threads).status());
  p.model = store.root() + "/policy/policy.ckpt";
  p.store_root = store.root();
  p.desc = variant.name() + " resnet_small, " + std::to_string(f.train_iterations) + " iterations";
  if (f.variant_name != "priv") {
    p.desc += "; perception " + std::to_string(f.perception_iterations) + " iterations";
  }
  std::fprintf(stderr, "vabs bench eval: trained %s in %.1f s\n", p.desc.c_str(), Seconds(t0));
  return p;
}

// --episodes episodes: NoCrash routes 0..24 of the first weather, then of the next.
std::vector<jobs::EvalEpisode> EvalEpisodes(const EvalFlags& f, sim::Density density) {
  std::vector<jobs::EvalEpisode> list;
  for (int i = 0; i < f.episodes; ++i) {
    const int route = i % sim::kNoCrashRoutes, weather = f.weathers[i / sim::kNoCrashRoutes];
    list.push_back({route, weather, jobs::EvalEpisodeSeed(f.eval_seed, route, weather, density)});
  }
  return list;
}

// One closed-loop run of every episode, timed.
struct TimedRun {
  std::vector<proto::Episode> rows;
  double wall_s = 0, cpu_s = 0;
  int64_t steps = 0;
};

// Runs `list` with at most `max_batch` episodes in lockstep (0: all of them).
Result<TimedRun> TimeClosedLoop(const jobs::LoadedAgent& agent,
                                const std::vector<jobs::EvalEpisode>& list,
                                jobs::EvalOptions options, int max_batch) {
  options.max_batch = max_batch;
  TimedRun t;
  const auto start = Clock::now();
  const double c0 = ProcessCpuS();
  VABS_ASSIGN_OR_RETURN(t.rows,
                        jobs::RunClosedLoop(*agent.policy, agent.perception.get(), list, options));
  t.cpu_s = ProcessCpuS() - c0;
  t.wall_s = Seconds(start);
  for (const auto& r : t.rows) t.steps += r.steps();
  return t;
}

// Where a step's time goes: CPU ms per episode-step of the policy's forward pass (and the
// perception model's, 0 without one) at batch 1 and at the full batch.
struct ForwardCost {
  double act1 = 0, actn = 0, perceive1 = 0, perceiven = 0;
};

// Measured on blank observations and frames: the cost does not depend on the content.
Result<ForwardCost> MeasureForwardCost(const jobs::LoadedAgent& agent, int episodes) {
  jobs::Policy& policy = *agent.policy;
  jobs::PerceptionModel* perception = agent.perception.get();
  const int pw = policy.width(), ph = policy.height();
  const int channels = policy.abstraction().kind == "rgb" ? 3 : 1;
  std::vector<uint8_t> blank(static_cast<size_t>(pw) * ph * channels, 0);
  auto act_cpu_ms = [&](int b, int calls) -> Result<double> {
    std::vector<jobs::Observation> obs(b, jobs::Observation{blank.data(), 3.0f, 2});
    std::vector<jobs::PolicyControls> out;
    VABS_RETURN_IF_ERROR(policy.Act(obs, &out));  // warm-up
    const double c0 = ProcessCpuS();
    for (int k = 0; k < calls; ++k) VABS_RETURN_IF_ERROR(policy.Act(obs, &out));
    return (ProcessCpuS() - c0) * 1e3 / calls / b;
  };
  auto perceive_cpu_ms = [&](int b, int calls) -> Result<double> {
    const size_t bytes = static_cast<size_t>(perception->width()) * perception->height() * 3;
    std::vector<uint8_t> rgb(bytes, 0);
    const std::vector<const uint8_t*> images(b, rgb.data());  // [b] × [H][W][3]
    std::vector<std::vector<uint8_t>> out;
    VABS_RETURN_IF_ERROR(perception->Abstract(images, &out));  // warm-up
    const double c0 = ProcessCpuS();
    for (int k = 0; k < calls; ++k) VABS_RETURN_IF_ERROR(perception->Abstract(images, &out));
    return (ProcessCpuS() - c0) * 1e3 / calls / b;
  };
  ForwardCost c;
  VABS_ASSIGN_OR_RETURN(c.act1, act_cpu_ms(1, 50));
  VABS_ASSIGN_OR_RETURN(c.actn, act_cpu_ms(episodes, std::max(2, 50 / episodes)));
  if (perception != nullptr) {
    VABS_ASSIGN_OR_RETURN(c.perceive1, perceive_cpu_ms(1, 50));
    VABS_ASSIGN_OR_RETURN(c.perceiven, perceive_cpu_ms(episodes, std::max(2, 50 / episodes)));
  }
  return c;
}

// The bench's JSON line; *match says whether both runs gave every episode the same outcome,
// steps and state hash.
nlohmann::json EvalJson(const EvalFlags& f, const jobs::LoadedAgent& agent,
                        const std::string& variant, const std::string& policy_desc,
                        const TimedRun& batched, const TimedRun& single, const ForwardCost& cost,
                        bool* match) {
  *match = true;
  int success = 0, collision = 0, timeout = 0;
  for (size_t i = 0; i < batched.rows.size(); ++i) {
    const auto &b = batched.rows[i], &s = single.rows[i];
    *match = *match && b.outcome() == s.outcome() && b.steps() == s.steps() &&
             b.state_hash() == s.state_hash();
    success += b.outcome() == proto::SUCCESS;
    timeout += b.outcome() == proto::TIMEOUT;
    collision += b.outcome() != proto::SUCCESS && b.outcome() != proto::TIMEOUT;
  }
  const int episodes = f.episodes;
  const double b_eps = episodes / batched.wall_s, s_eps = episodes / single.wall_s;
  const double single_ms_per_step = single.cpu_s * 1e3 / single.steps;
  const double batched_ms_per_step = batched.cpu_s * 1e3 / batched.steps;
  nlohmann::json j = {{"bench", "eval"},
                      {"batched_episodes_per_s", Round(b_eps, 0.001)},
                      {"single_episodes_per_s", Round(s_eps, 0.001)},
                      {"ratio", Round(b_eps / s_eps, 0.01)},
                      {"batched_steps_per_s", Round(batched.steps / batched.wall_s, 1)},
                      {"single_steps_per_s", Round(single.steps / single.wall_s, 1)},
                      {"batched_episodes_per_cpu_s", Round(episodes / batched.cpu_s, 0.001)},
                      {"single_episodes_per_cpu_s", Round(episodes / single.cpu_s, 0.001)},
                      {"cpu_ratio", Round(single.cpu_s / batched.cpu_s, 0.01)},
                      {"episodes", episodes},
                      {"steps", batched.steps},
                      {"single_cpu_ms_per_step", Round(single_ms_per_step, 0.001)},
                      {"batched_cpu_ms_per_step", Round(batched_ms_per_step, 0.001)},
                      {"policy_cpu_ms_per_step_batch1", Round(cost.act1, 0.001)},
                      {"policy_cpu_ms_per_step_batched", Round(cost.actn, 0.001)},
                      {"outcomes_match", *match},
                      {"success", success},
                      {"collision", collision},
                      {"timeout", timeout},
                      {"max_steps", f.max_steps},
                      {"town", f.town},
                      {"density", f.density_name},
                      {"threads", f.threads},
                      {"width", agent.policy->width()},
                      {"height", agent.policy->height()},
                      {"variant", variant},
                      {"policy", policy_desc}};
  if (const jobs::PerceptionModel* perception = agent.perception.get()) {
    // One image per episode-step: the perception's CPU ms per image against the whole step's.
    const double gflop = perception->ForwardFlops() / 1e9;
    j["perception_cpu_ms_per_image_batch1"] = Round(cost.perceive1, 0.001);
    j["perception_cpu_ms_per_image_batched"] = Round(cost.perceiven, 0.001);
    j["perception_gflop_per_image"] = Round(gflop, 1e-5);
    j["perception_gflops_per_s_batched"] = Round(gflop * 1e3 / cost.perceiven, 0.01);
    j["perception_share_of_step_single"] = Round(cost.perceive1 / single_ms_per_step, 0.001);
    j["perception_share_of_step_batched"] = Round(cost.perceiven / batched_ms_per_step, 0.001);
    j["perception_width"] = perception->width();
    j["perception_height"] = perception->height();
  }
  return j;
}

}  // namespace

int RunBenchTrain(int argc, char** argv) {
  CLI::App app{"CILRS training samples/s: the TRAIN_POLICY job against the same model and loop "
               "as a PyTorch script (same libtorch), side by side; one JSON line per thread count"};
  TrainFlags f;
  AddTrainFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  const char* kName = "train";
  if (Status s = CheckTrainFlags(f); !s.ok()) return Fail(kName, s);

  Store store(f.keep);
  const auto t0 = Clock::now();
  const proto::Variant variant = VariantOf("priv", f.classes, 0);
  if (Status s = BuildDataset(store, variant, f.frames, f.width, f.height, {}); !s.ok()) {
    return Fail(kName, s);
  }
  const std::string raw = store.root() + "/abstraction.raw";
  int64_t n_train = 0;
  if (Status s = ExportRaw(store.root() + "/abstract/abstraction", raw, f.classes, &n_train);
      !s.ok()) {
    return Fail(kName, s);
  }
  std::fprintf(stderr, "vabs bench train: %lld training samples at %d×%d, %d classes (%.1f s)\n",
               static_cast<long long>(n_train), f.width, f.height, f.classes, Seconds(t0));
  auto fill_ms = FillInputCpuMs(store, f);
  if (!fill_ms.ok()) return Fail(kName, fill_ms.status());

  for (int t : f.threads) {
    auto runs = RunTrainRepeats(store, variant, raw, f, t);
    if (!runs.ok()) return Fail(kName, runs.status());
    const nlohmann::json j = TrainJson(f, *runs, t, *fill_ms, n_train);
    std::printf("%s\n", j.dump().c_str());
    std::fflush(stdout);
  }
  return 0;
}

int RunBenchEval(int argc, char** argv) {
  CLI::App app{"Closed-loop evaluation episodes/s: every episode batched in lockstep against one "
               "episode at a time, same policy, routes and seeds; one JSON line"};
  EvalFlags f;
  AddEvalFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  const char* kName = "eval";
  if (Status s = CheckEvalFlags(f); !s.ok()) return Fail(kName, s);
  auto density = sim::ParseDensity(f.density_name);
  if (!density.ok()) return Fail(kName, density.status());

  Store store(f.keep);
  auto policy = PreparePolicy(store, f);
  if (!policy.ok()) return Fail(kName, policy.status());
  auto agent = jobs::LoadAgent(policy->model, policy->store_root);
  if (!agent.ok()) return Fail(kName, agent.status());
  jobs::SetComputeThreads(f.threads);
  jobs::PerceptionModel* perception = agent->perception.get();
  const std::string kind = agent->policy->abstraction().kind;
  const std::string variant = kind == "privileged" ? "priv" : kind == "standard" ? "std" : kind;
  if (perception != nullptr) {
    std::fprintf(stderr, "vabs bench eval: %s policy at %d×%d, its perception at %d×%d\n",
                 variant.c_str(), agent->policy->width(), agent->policy->height(),
                 perception->width(), perception->height());
  }

  const std::vector<jobs::EvalEpisode> list = EvalEpisodes(f, *density);
  jobs::EvalOptions options;
  options.town = f.town;
  options.density = *density;
  options.max_steps = f.max_steps;
  auto batched = TimeClosedLoop(*agent, list, options, /*max_batch=*/0);
  if (!batched.ok()) return Fail(kName, batched.status());
  auto single = TimeClosedLoop(*agent, list, options, /*max_batch=*/1);
  if (!single.ok()) return Fail(kName, single.status());
  auto cost = MeasureForwardCost(*agent, f.episodes);
  if (!cost.ok()) return Fail(kName, cost.status());

  bool match = true;
  const nlohmann::json j =
      EvalJson(f, *agent, variant, policy->desc, *batched, *single, *cost, &match);
  std::printf("%s\n", j.dump().c_str());
  return match ? 0 : 1;
}

}  // namespace vabs::bench
