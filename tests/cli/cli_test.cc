// What a new user trips over: every error path of the vabs binary as a user meets it — real
// `vabs` processes, their exit codes and the words of their messages — and the documented
// commands as written.
// This file: usage, help and dispatch, numeric ranges, the simulator's images, replays and
// videos; cli_study_test.cc: study files and the orchestrator's commands.
#include <gtest/gtest.h>
#include <jpeglib.h>

#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <sstream>

#include "tests/cli/cli_util.h"

namespace vabs::testing {
namespace {

// ---- usage and dispatch ----

TEST(Cli, MainUsageListsEverySimCommand) {
  TempDir dir;
  const Ran r = Vabs(dir, {"--help"});
  EXPECT_EQ(r.rc, 0);
  EXPECT_HAS(r.out, "episode, nocrash, map, routes, render, video");
}

TEST(Cli, BenchWithoutANameListsTheBenchmarks) {
  TempDir dir;
  for (const auto& args : {std::vector<std::string>{"bench"}, {"bench", "-h"}, {"bench", "foo"}}) {
    const Ran r = Vabs(dir, args);
    const std::string& text = args.size() == 2 && args[1] == "-h" ? r.out : r.err;
    EXPECT_EQ(r.rc, args.size() == 2 && args[1] == "-h" ? 0 : 2) << args.back();
    for (const char* name : {"dispatch", "sim", "render"}) EXPECT_HAS(text, name);
    EXPECT_LACKS(r.out + r.err, "not built yet");
  }
  EXPECT_HAS(Vabs(dir, {"bench", "foo"}).err, "unknown benchmark \"foo\"");
}

// OpenBLAS's kernels are pinned (shared/blas_kernels.h) unless the user chose them.
TEST(Cli, TheBlasKernelsArePinnedUnlessTheUserChoseThem) {
#if defined(__x86_64__)
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    GTEST_SKIP() << "this CPU has no AVX2: OpenBLAS keeps its own choice";
  }
  TempDir dir;
  const char* before = std::getenv("OPENBLAS_CORETYPE");
  const std::string saved = before != nullptr ? before : "";
  unsetenv("OPENBLAS_CORETYPE");
  const Ran pinned = Vabs(dir, {"--version"});
  setenv("OPENBLAS_CORETYPE", "Zen", 1);
  const Ran chosen = Vabs(dir, {"--version"});
  if (before != nullptr) {
    setenv("OPENBLAS_CORETYPE", saved.c_str(), 1);
  } else {
    unsetenv("OPENBLAS_CORETYPE");
  }
  EXPECT_EQ(pinned.rc, 0);
  EXPECT_HAS(pinned.out, "blas kernels: Haswell");
  EXPECT_HAS(chosen.out, "blas kernels: Zen");
#else
  GTEST_SKIP() << "the pin is for x86-64";
#endif
}

TEST(Cli, HelpShowsDefaults) {
  TempDir dir;
  const Ran coordinator = Vabs(dir, {"coordinator", "--help"});
  EXPECT_EQ(coordinator.rc, 0);
  EXPECT_HAS(coordinator.out, "tcp://127.0.0.1:5555");  // the default bind is loopback
  EXPECT_HAS(Vabs(dir, {"dashboard", "--help"}).out, "127.0.0.1:8080");
  EXPECT_HAS(Vabs(dir, {"sim", "episode", "--help"}).out, "Town02");
}

TEST(Cli, VersionAndHelpOfEveryCommand) {
  TempDir dir;
  const Ran version = Vabs(dir, {"--version"});
  EXPECT_EQ(version.rc, 0);
  EXPECT_EQ(version.out.rfind("vabs 0.", 0), 0u) << version.out;
  EXPECT_HAS(Vabs(dir, {"--help"}).out, "--version");
  // --help exits 0, and its usage line names the command as a user types it.
  for (const auto& command :
       std::vector<std::vector<std::string>>{{"local"}, {"coordinator"}, {"worker"}, {"status"},
                                             {"plan"}, {"report"}, {"dashboard"}, {"cost"},
                                             {"keygen"}, {"drive"}, {"retry"},
                                             {"bench", "dispatch"},
                                             {"bench", "sim"}, {"bench", "render"},
                                             {"bench", "train"}, {"bench", "eval"},
                                             {"bench", "perception"}, {"bench", "collect"}}) {
    std::vector<std::string> args = command;
    args.push_back("--help");
    const Ran r = Vabs(dir, args);
    std::string name = "vabs";
    for (const auto& a : command) name += " " + a;
    EXPECT_EQ(r.rc, 0) << name << "\n" << r.err;
    EXPECT_HAS(r.out, "Usage: " + name + " ");
  }
  // The top-level help lists every benchmark.
  EXPECT_HAS(Vabs(dir, {"--help"}).out, "perception, collect");
}

// A flag no command has is a usage error: exit 2 (docs/cli.md), never CLI11's own codes
// (105–110), in every command.
TEST(Cli, AnUnknownFlagExitsTwoInEveryCommand) {
  TempDir dir;
  for (const auto& command : std::vector<std::vector<std::string>>{
           {"local"}, {"coordinator"}, {"worker"}, {"status"}, {"plan"}, {"report"},
           {"dashboard"}, {"cost"}, {"keygen"}, {"drive"}, {"retry"}, {"models"}, {"export"},
           {"perception", "show"}, {"dataset", "stats"}, {"sim", "render"}, {"sim", "weathers"},
           {"bench", "dispatch"}, {"bench", "sim"}}) {
    std::vector<std::string> args = command;
    args.push_back("--no-such-flag");
    const Ran r = Vabs(dir, args);
    std::string name = "vabs";
    for (const auto& a : command) name += " " + a;
    EXPECT_EQ(r.rc, 2) << name << "\n" << r.err;
  }
}

TEST(Cli, NumericOptionsShowTheirDefaultAndRange) {
  TempDir dir;
  const Ran worker = Vabs(dir, {"worker", "--help"});
  EXPECT_HAS(worker.out, "--threads INT:INT in [1 - 256]=1");
  EXPECT_HAS(worker.out, "--device TEXT=cpu");
  const Ran local = Vabs(dir, {"local", "--help"});
  EXPECT_HAS(local.out, "0 = auto: 32 s + twice the liveness window");
  EXPECT_HAS(local.out, "beside --db");
  EXPECT_HAS(Vabs(dir, {"bench", "perception", "--help"}).out, "--infer-batch INT:INT in [1 - 1024]=64");
  EXPECT_HAS(Vabs(dir, {"bench", "train", "--help"}).out, "--iterations INT:INT in [1 - 1000000]=30");
  EXPECT_HAS(Vabs(dir, {"bench", "collect", "--help"}).out, "--width INT:INT in [16 - 2048]=200");
  EXPECT_HAS(Vabs(dir, {"bench", "eval", "--help"}).out,
             "--variant TEXT:{priv,std,hybrid}=priv");
  // A bad value is a usage error (2), from every bench as from every command.
  EXPECT_EQ(Vabs(dir, {"bench", "eval", "--episodes", "0"}).rc, 2);
  EXPECT_EQ(Vabs(dir, {"bench", "collect", "--width", "4"}).rc, 2);
}

// The perception bench times the real training step per phase and runs the same net and loop
// in PyTorch (Debian's python3-torch, a test dependency) under both allocator settings.
TEST(Cli, BenchPerceptionBreaksTrainingIntoPhasesBesidePyTorch) {
  TempDir dir;
  for (const std::string kind : {"standard", "hybrid"}) {
    const Ran r = Vabs(dir, {"bench", "perception", "--kind", kind, "--threads", "1",
                             "--seconds", "0.3", "--width", "64", "--height", "32"},
                       std::chrono::seconds(100));
    ASSERT_EQ(r.rc, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["kind"], kind);
    EXPECT_GT(j["train_images_per_s"].get<double>(), 0);
    EXPECT_GT(j["python_train_images_per_s"].get<double>(), 0);
    EXPECT_GT(j["python_default_train_images_per_s"].get<double>(), 0);
    EXPECT_NEAR(j["ratio"].get<double>(),
                j["train_images_per_s"].get<double>() / j["python_train_images_per_s"].get<double>(),
                0.05 * j["ratio"].get<double>());
    // The phases account for the step: their sum is the total, and the total is the inverse
    // of the rate within the timer's slack.
    const auto& ph = j["train_ms_per_image"];
    double sum = 0;
    for (const char* p : {"augment", "assemble", "encode", "segment", "seg_loss", "backward",
                          "optimizer"}) {
      ASSERT_TRUE(ph.contains(p)) << p;
      EXPECT_GT(ph[p].get<double>(), 0) << p;
      sum += ph[p].get<double>();
    }
    ASSERT_EQ(ph.contains("detect"), kind == "hybrid");
    if (kind == "hybrid") {
      for (const char* p : {"targets", "detect", "det_loss"}) sum += ph[p].get<double>();
    }
    EXPECT_NEAR(sum, ph["total"].get<double>(), 0.02);
    EXPECT_NEAR(ph["total"].get<double>(), 1e3 / j["train_images_per_s"].get<double>(),
                0.25 * ph["total"].get<double>());
  }
  const Ran bad = Vabs(dir, {"bench", "perception", "--script", (dir / "missing.py")});
  EXPECT_EQ(bad.rc, 2);
  EXPECT_HAS(bad.err, "--no-python");
}

// The eval bench builds a Standard and a Hybrid policy with the real jobs, as a study does, and
// reports what perception costs inside the closed loop; a privileged policy has no perception.
// The perception trains 20 iterations: after 5 its class scores are near ties, where a batch
// and a single image (other convolution kernels, other rounding) can pick different classes.
TEST(Cli, BenchEvalMeasuresPerceptionInTheLoop) {
  TempDir dir;
  const std::vector<std::string> small = {"--episodes", "4", "--max-steps", "40", "--width",
                                          "64", "--height", "32", "--train-iterations", "5",
                                          "--perception-iterations", "20"};
  for (const std::string variant : {"std", "hybrid"}) {
    std::vector<std::string> args = {"bench", "eval", "--variant", variant};
    args.insert(args.end(), small.begin(), small.end());
    const Ran r = Vabs(dir, args, std::chrono::seconds(100));
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_HAS(r.err, variant + " policy at 64×32, its perception at 64×32");
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["variant"], variant);
    EXPECT_EQ(j["outcomes_match"], true);
    EXPECT_EQ(j["perception_width"], 64);
    EXPECT_EQ(j["perception_height"], 32);
    EXPECT_EQ(j["width"], 64);
    for (const char* share :
         {"perception_share_of_step_single", "perception_share_of_step_batched"}) {
      ASSERT_TRUE(j.contains(share)) << share;
      EXPECT_GT(j[share].get<double>(), 0) << share;
      EXPECT_LE(j[share].get<double>(), 1) << share;
    }
    EXPECT_GT(j["perception_cpu_ms_per_image_batch1"].get<double>(), 0);
    EXPECT_GT(j["perception_cpu_ms_per_image_batched"].get<double>(), 0);
    const double gflop = j["perception_gflop_per_image"].get<double>();
    EXPECT_GT(gflop, 0);
    // GFLOP/s is the GFLOP of one image over its CPU time.
    EXPECT_NEAR(j["perception_gflops_per_s_batched"].get<double>(),
                gflop * 1e3 / j["perception_cpu_ms_per_image_batched"].get<double>(),
                0.01 * j["perception_gflops_per_s_batched"].get<double>());
    EXPECT_GT(j["batched_cpu_ms_per_step"].get<double>(), 0);  // existing fields stay
    EXPECT_GT(j["policy_cpu_ms_per_step_batched"].get<double>(), 0);
  }
  const Ran priv = Vabs(dir, {"bench", "eval", "--episodes", "2", "--max-steps", "20",
                              "--train-iterations", "5"});
  ASSERT_EQ(priv.rc, 0) << priv.err;
  const auto j = nlohmann::json::parse(priv.out);
  EXPECT_EQ(j["variant"], "priv");
  EXPECT_FALSE(j.contains("perception_share_of_step_batched"));
  const Ran bad = Vabs(dir, {"bench", "eval", "--variant", "foo"});
  EXPECT_EQ(bad.rc, 2);
  EXPECT_HAS(bad.err, "--variant: foo not in {priv,std,hybrid}");
}

TEST(Cli, WorkerRefusesADeviceItCannotUse) {
  TempDir dir;
  const Ran r = Vabs(dir, {"worker", "--connect", "tcp://127.0.0.1:1", "--device", "tpu"});
  EXPECT_EQ(r.rc, 2) << r.err;
  EXPECT_HAS(r.err, "--device tpu");
}

// ---- numeric options have ranges; no OpenCV exception escapes ----

TEST(Cli, NegativeAndOutOfRangeNumbersAreRefused) {
  TempDir dir;
  const std::vector<std::vector<std::string>> cases = {
      {"sim", "episode", "--seed", "-1"},
      {"sim", "episode", "--trace", "-5"},
      {"sim", "episode", "--route", "25"},
      {"sim", "nocrash", "--threads", "-2"},
      {"sim", "map", "--out", dir / "m.png", "--steps", "-10"},
      {"sim", "map", "--out", dir / "m.png", "--px-per-m", "-2"},
      {"sim", "map", "--out", dir / "m.png", "--px-per-m", "0"},
      {"sim", "video", "--out", dir / "v.avi", "--max-steps", "-1"},
      {"sim", "render", "--out", dir / "f.png", "--weather", "15"},
      {"sim", "routes", "--seed", "-3"},
      {"local", "x.textproto", "--workers", "0"},
      {"coordinator", "--noop-jobs", "-4"},
      {"dashboard", "x.db", "--poll-ms", "-1"},
  };
  for (const auto& args : cases) {
    const Ran r = Vabs(dir, args);
    std::string line;
    for (const auto& a : args) line += a + " ";
    EXPECT_EQ(r.rc, 2) << line << "\n" << r.err;
    // CLI11 names the option and its range; never an OpenCV assertion or an abort.
    EXPECT_LACKS(r.err, "OpenCV");
    EXPECT_TRUE(Has(r.err, args[args.size() - 2] + ": ")) << line << "\n" << r.err;
    EXPECT_TRUE(Has(r.err, "not in range") || Has(r.err, "must be a whole number >= 0"))
        << line << "\n"
        << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "v.avi"));
}

TEST(Cli, SimImageCommandsNeedOutAndNameTheirFormat) {
  TempDir dir;
  for (const char* command : {"render", "map", "video"}) {
    const Ran r = Vabs(dir, {"sim", command});
    EXPECT_EQ(r.rc, 2) << command;
    EXPECT_HAS(r.err, "--out is required");
  }
  const Ran mp4 = Vabs(dir, {"sim", "video", "--out", dir / "v.mp4"});
  EXPECT_EQ(mp4.rc, 2);
  EXPECT_HAS(mp4.err, "MJPEG in an AVI container");
  EXPECT_HAS(mp4.err, ".avi");
  // An extension OpenCV has no writer for throws inside imwrite: caught at the command.
  const Ran xyz = Vabs(dir, {"sim", "render", "--out", dir / "f.xyz"});
  EXPECT_EQ(xyz.rc, 1);
  EXPECT_HAS(xyz.err, "vabs sim render");
}

TEST(Cli, MapHasALegendPanel) {
  TempDir dir;
  const Ran r =
      Vabs(dir, {"sim", "map", "--town", "Town01", "--out", dir / "m.png", "--steps", "0"});
  ASSERT_EQ(r.rc, 0) << r.err;
  const cv::Mat img = cv::imread(dir / "m.png");
  ASSERT_FALSE(img.empty());
  // The panel: 210 px of dark background on the right, with light text in it.
  const cv::Mat panel = img(cv::Rect(img.cols - 210, 0, 210, img.rows));
  int background = 0, text = 0;
  for (int y = 0; y < panel.rows; ++y) {
    for (int x = 0; x < panel.cols; ++x) {
      const cv::Vec3b p = panel.at<cv::Vec3b>(y, x);
      background += p == cv::Vec3b(30, 30, 30);
      text += p[0] > 200 && p[1] > 200 && p[2] > 200;
    }
  }
  EXPECT_GT(background, panel.rows * panel.cols / 2);
  EXPECT_GT(text, 500);
}

// ---- replays and videos ----

std::vector<std::string> Split(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

TEST(Cli, NoCrashEpisodeLinesReplayWithSimEpisode) {
  TempDir dir;
  const Ran nocrash = Vabs(dir, {"sim", "nocrash", "--town", "Town02", "--densities", "dense",
                                 "--episodes", "--json", "--threads", "2"});
  ASSERT_EQ(nocrash.rc, 0) << nocrash.err;
  std::vector<nlohmann::json> episodes;
  std::istringstream lines(nocrash.out);
  for (std::string line; std::getline(lines, line);) {
    auto j = nlohmann::json::parse(line);
    if (j.contains("replay")) episodes.push_back(j);
  }
  ASSERT_EQ(episodes.size(), 25u);
  // Replay a success and, if there is one, an episode that is not: same outcome, steps, hash.
  std::vector<nlohmann::json> picked = {episodes[0]};
  for (const auto& e : episodes) {
    if (e["outcome"] != episodes[0]["outcome"]) {
      picked.push_back(e);
      break;
    }
  }
  for (const auto& e : picked) {
    auto words = Split(e["replay"].get<std::string>());
    ASSERT_GE(words.size(), 3u);
    ASSERT_EQ(words[0], "vabs");
    words.erase(words.begin());
    const Ran replay = Vabs(dir, words);
    ASSERT_EQ(replay.rc, 0) << replay.err;
    const auto r = nlohmann::json::parse(replay.out);
    EXPECT_EQ(r["outcome"], e["outcome"]) << e["replay"];
    EXPECT_EQ(r["steps"], e["steps"]) << e["replay"];
    EXPECT_EQ(r["state_hash"], e["state_hash"]) << e["replay"];
    EXPECT_EQ(r["seed"], e["seed"]) << e["replay"];
  }
}

// Counts libjpeg's warnings (e.g. "premature end of data segment") instead of printing them.
struct JpegCheck {
  jpeg_error_mgr err;
  int warnings = 0;
  std::string first;
};

void CountWarning(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* check = reinterpret_cast<JpegCheck*>(cinfo->err);
  if (check->warnings++ == 0) {
    char text[JMSG_LENGTH_MAX];
    (*cinfo->err->format_message)(cinfo, text);
    check->first = text;
  }
}

// Decodes one JPEG fully; returns the number of warnings and the first one.
int DecodeJpeg(const std::string& bytes, int* width, int* height, std::string* first) {
  JpegCheck check;
  jpeg_decompress_struct cinfo;
  cinfo.err = jpeg_std_error(&check.err);
  check.err.emit_message = CountWarning;
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size());
  jpeg_read_header(&cinfo, TRUE);
  jpeg_start_decompress(&cinfo);
  std::vector<unsigned char> row(cinfo.output_width * cinfo.output_components);
  while (cinfo.output_scanline < cinfo.output_height) {
    unsigned char* p = row.data();
    jpeg_read_scanlines(&cinfo, &p, 1);
  }
  *width = static_cast<int>(cinfo.output_width);
  *height = static_cast<int>(cinfo.output_height);
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  *first = check.first;
  return check.warnings;
}

uint32_t Le32(const std::string& b, size_t at) {
  return static_cast<uint32_t>(static_cast<unsigned char>(b[at])) |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 1])) << 8 |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 2])) << 16 |
         static_cast<uint32_t>(static_cast<unsigned char>(b[at + 3])) << 24;
}

// The frames of an MJPEG AVI: the 00dc chunks of its movi list, walked from the RIFF header.
std::vector<std::string> AviFrames(const std::string& avi, uint32_t* header_frames) {
  std::vector<std::string> frames;
  if (avi.size() < 12 || avi.compare(0, 4, "RIFF") != 0 || avi.compare(8, 4, "AVI ") != 0)
    return frames;
  *header_frames = 0;
  std::function<void(size_t, size_t)> walk = [&](size_t at, size_t end) {
    while (at + 8 <= end) {
      const std::string id = avi.substr(at, 4);
      const uint32_t size = Le32(avi, at + 4);
      if (at + 8 + size > avi.size()) return;
      if (id == "LIST") {
        walk(at + 12, at + 8 + size);
      } else if (id == "avih") {
        *header_frames = Le32(avi, at + 8 + 16);
      } else if (id == "00dc") {
        frames.push_back(avi.substr(at + 8, size));
      }
      at += 8 + size + (size & 1);
    }
  };
  walk(12, avi.size());
  return frames;
}

TEST(Cli, VideoFramesAllDecodeWithoutJpegWarnings) {
  TempDir dir;
  // 150 frames: OpenCV 4.6's MJPEG writer cut about one frame in 32 short; this would see ~5.
  const Ran r = Vabs(dir, {"sim", "video", "--town", "Town01", "--density", "dense", "--route", "3",
                           "--max-steps", "150", "--scale", "2", "--out", dir / "v.avi", "--json"});
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["frames"], 150);
  uint32_t header_frames = 0;
  const auto frames = AviFrames(Slurp(dir / "v.avi"), &header_frames);
  ASSERT_EQ(frames.size(), 150u);
  EXPECT_EQ(header_frames, 150u);
  for (size_t i = 0; i < frames.size(); ++i) {
    int w = 0, h = 0;
    std::string first;
    EXPECT_EQ(DecodeJpeg(frames[i], &w, &h, &first), 0) << "frame " << i << ": " << first;
    EXPECT_EQ(w, 2 * 200 * 2);
  }
  // A player reads the container: OpenCV's AVI reader finds every frame.
  cv::VideoCapture capture(dir / "v.avi");
  ASSERT_TRUE(capture.isOpened());
  int read = 0;
  for (cv::Mat frame; capture.read(frame);) {
    EXPECT_EQ(frame.cols, 800);
    ++read;
  }
  EXPECT_EQ(read, 150);
}

}  // namespace
}  // namespace vabs::testing
