// The collect benchmark. Each size runs `vabs bench collect --child` (the real RunJob of a
// COLLECT spec into a scratch store) and is measured from outside with wait4's rusage.
#include "bench/bench_collect.h"

#include <stdlib.h>
#include <sys/resource.h>
#include <sys/wait.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "jobs/job.h"
#include "shared/subprocess.h"
#include "shared/command_line.h"

namespace vabs::bench {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int Fail(const std::string& message) {
  std::fprintf(stderr, "vabs bench collect: %s\n", message.c_str());
  return 1;
}

struct Options {
  std::vector<int> frames = {1000, 6000};
  int width = 200, height = 88;
  bool perception = false;
  uint64_t seed = 1;
  std::string scratch = "/tmp";
};

// The child: one collect job, one JSON line on stdout.
int RunChild(const Options& o, int frames, const std::string& out_dir) {
  proto::JobSpec spec;
  spec.set_kind(proto::COLLECT);
  spec.set_key("bench_collect");
  spec.set_seed(o.seed);
  auto* p = spec.mutable_collect();
  p->set_town("Town01");
  for (int w : {1, 3, 6, 8}) p->add_weathers(w);
  p->set_frames(frames);
  p->set_perception(o.perception);
  p->set_image_width(o.width);
  p->set_image_height(o.height);
  jobs::JobContext context;
  context.store_root = out_dir;
  context.output_dir = out_dir + "/out";
  fs::create_directories(context.output_dir);
  const auto start = Clock::now();
  auto result = jobs::RunJob(spec, context);
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  if (!result.ok()) return Fail(result.status().ToString());
  if (!result->ok()) return Fail(result->error());
  nlohmann::json line = {{"seconds", seconds}};
  for (const auto& m : result->metrics()) line[m.name()] = m.value();
  std::printf("%s\n", line.dump().c_str());
  return 0;
}

}  // namespace

int RunBenchCollect(int argc, char** argv) {
  CLI::App app{"Peak RSS and speed of the real collect job at several sizes (one process each)"};
  Options o;
  bool child = false, json = true;
  int child_frames = 0;
  std::string child_dir;
  app.option_defaults()->always_capture_default();
  app.add_option("--frames", o.frames, "frame counts to collect, one run each")
      ->expected(1, 16)
      ->check(CLI::Range(1, 100000000));
  app.add_option("--width", o.width, "image width")->check(CLI::Range(16, 2048));
  app.add_option("--height", o.height, "image height")->check(CLI::Range(16, 2048));
  app.add_flag("--perception", o.perception, "the perception set (front camera) instead");
  app.add_option("--seed", o.seed, "job seed");
  app.add_option("--scratch", o.scratch, "folder for the temporary datasets");
  app.add_flag("--json", json, "(the output is always JSON lines)");
  app.add_flag("--child", child)->group("");
  app.add_option("--child-frames", child_frames)->group("");
  app.add_option("--child-dir", child_dir)->group("");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (child) return RunChild(o, child_frames, child_dir);
  for (int f : o.frames) {
    if (f < 1) return Fail("--frames must be >= 1");
  }

  std::vector<nlohmann::json> lines;
  for (int frames : o.frames) {
    std::string tmpl = o.scratch + "/vabs_bench_collect_XXXXXX";
    if (mkdtemp(tmpl.data()) == nullptr) return Fail("cannot create a folder in " + o.scratch);
    const std::string dir = tmpl;
    const std::string out = dir + "/child.json";
    std::vector<std::string> args = {"vabs",     "bench",         "collect",
                                     "--child",  "--child-frames", std::to_string(frames),
                                     "--child-dir", dir,           "--width",
                                     std::to_string(o.width), "--height", std::to_string(o.height),
                                     "--seed",   std::to_string(o.seed)};
    if (o.perception) args.push_back("--perception");
    SpawnSpec spec;
    spec.exe = kSelfExe;
    spec.argv = args;
    spec.stdout_path = out;
    spec.truncate = true;
    auto pid = Spawn(spec);
    if (!pid.ok()) return Fail("cannot start /proc/self/exe");
    // wait4, not the shared waits: the measurement is the child's rusage.
    int status = 0;
    rusage usage{};
    wait4(*pid, &status, 0, &usage);
    std::ifstream in(out);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::error_code ec;
    fs::remove_all(dir, ec);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      return Fail("the collect run of " + std::to_string(frames) + " frames failed");
    }
    const auto r = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (r.is_discarded() || !r.contains("samples")) return Fail("bad child output: " + text);
    const double samples = r["samples"].get<double>();
    const double seconds = r["seconds"].get<double>();
    nlohmann::json line = {
        {"bench", "collect"},
        {"set", o.perception ? "perception" : "control"},
        {"width", o.width},
        {"height", o.height},
        {"frames", samples},
        {"episodes", r.value("episodes", 0.0)},
        {"seconds", seconds},
        {"frames_per_s", samples / seconds},
        {"cpu_s", usage.ru_utime.tv_sec + 1e-6 * usage.ru_utime.tv_usec +
                      usage.ru_stime.tv_sec + 1e-6 * usage.ru_stime.tv_usec},
        {"peak_rss_mb", usage.ru_maxrss / 1024.0},  // ru_maxrss is in KiB on Linux
        {"bytes_per_frame", r.value("bytes", 0.0) / samples},
        {"raw_bytes_per_frame", static_cast<double>(o.width) * o.height * 4}};
    std::printf("%s\n", line.dump().c_str());
    std::fflush(stdout);
    lines.push_back(line);
  }
  if (lines.size() >= 2) {
    const auto& a = lines.front();
    const auto& b = lines.back();
    nlohmann::json summary = {
        {"bench", "collect_summary"},
        {"frames_ratio", b["frames"].get<double>() / a["frames"].get<double>()},
        {"peak_rss_ratio", b["peak_rss_mb"].get<double>() / a["peak_rss_mb"].get<double>()},
        {"peak_rss_growth_mb", b["peak_rss_mb"].get<double>() - a["peak_rss_mb"].get<double>()}};
    std::printf("%s\n", summary.dump().c_str());
  }
  return 0;
}

}  // namespace vabs::bench
