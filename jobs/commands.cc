// `vabs drive MODEL --town Town02 --weather 14 --density regular --route 4 --out ep.avi`:
// one closed-loop episode of a trained policy, recorded as MJPEG: RGB | the abstraction the
// policy saw | command, speed and controls. Prints the episode's outcome as a JSON line.
#include "jobs/commands.h"

#include <CLI/CLI.hpp>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/evaluation.h"
#include "jobs/kinds.h"
#include "shared/command_line.h"
#include "shared/exit_code.h"
#include "sim/classes.h"
#include "sim/expert.h"
#include "sim/mjpeg_avi.h"
#include "sim/nocrash.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

int Fail(const Status& s) {
  std::fprintf(stderr, "vabs drive: %s\n", s.ToString().c_str());
  return ExitCodeOf(s);
}

// Colours of a policy's reduced class ids (the simulator's palette of the class they stand for).
std::vector<cv::Vec3b> AbstractionPalette(const PolicyAbstraction& a) {
  std::vector<cv::Vec3b> palette(256, cv::Vec3b(0, 0, 0));
  if (a.kind == "rgb") return palette;
  const auto names = ClassNames(a.classes);
  for (size_t i = 0; i < names.size(); ++i) {
    uint8_t rgb[3];
    sim::LabelColour(static_cast<uint8_t>(*sim::ClassFromName(names[i])), rgb);
    palette[i] = cv::Vec3b(rgb[2], rgb[1], rgb[0]);  // BGR
  }
  return palette;
}

// The flags of `vabs drive`.
struct DriveFlags {
  std::string model, perception_path, town = "Town02", density_name = "regular", out = "drive.avi";
  std::string trace, episode_seed;
  int weather = 14, route = 0, scale = 3, threads = 1;
  uint64_t seed = 0;
  bool json_flag = false;
};

void AddDriveFlags(CLI::App& app, DriveFlags& f) {
  app.add_option("MODEL", f.model,
                 "a policy: <store>/<key>/policy.ckpt or its folder <store>/<key>")
      ->required();
  app.add_option("--perception", f.perception_path,
                 "a privileged policy drives on this perception model's output instead of the "
                 "ground truth: <store>/<key>/perception.ckpt (cross perception)");
  app.add_option("--town", f.town, "Town01 or Town02")->capture_default_str();
  app.add_option("--weather", f.weather, "CARLA weather id (test: 10, 14)")
      ->check(CLI::Range(0, 14))
      ->capture_default_str();
  app.add_option("--density", f.density_name, "empty, regular or dense")->capture_default_str();
  app.add_option("--route", f.route, "NoCrash route 0..24")
      ->check(CLI::Range(0, 24))
      ->capture_default_str();
  app.add_option("--seed", f.seed, "evaluation seed (traffic, lights)")->capture_default_str();
  app.add_option("--episode-seed", f.episode_seed,
                 "replay one episode of a study: its own seed, as the study file's episodes "
                 "table and `vabs export --episodes` list it (signed or not); replaces --seed");
  app.add_option("--out", f.out, "output video (.avi, MJPEG)")->required();
  app.add_option("--scale", f.scale, "upscale factor of the video")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  app.add_option("--threads", f.threads, "torch threads")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  app.add_option("--trace", f.trace,
                 "also write every step as CSV: the ego, the policy's controls and target speed, "
                 "and what the expert would do in its place (its controls, target speed, reason "
                 "and lead-vehicle gap)");
  app.add_flag("--json", f.json_flag, "(the summary is always one JSON line)");
}

// --perception: a privileged policy drives on that model's output instead of the ground truth.
// `perception_path` may name the model's folder; it is completed to the file.
Status AttachPerception(LoadedAgent& agent, std::string& perception_path) {
  const PolicyAbstraction& abs = agent.policy->abstraction();
  if (abs.kind != "privileged") {
    return Status::InvalidArgument("--perception " + perception_path + ": the policy is " +
                                   abs.kind +
                                   "; only a privileged policy takes another "
                                   "perception");
  }
  if (fs::is_directory(perception_path)) perception_path += "/perception.ckpt";
  VABS_ASSIGN_OR_RETURN(agent.perception, PerceptionModel::LoadForDriving(perception_path));
  return Status::Ok();
}

// One video frame of a step: RGB | the abstraction the policy saw (the labels when it saw
// RGB) | a status line, each image `scale` times the policy's w × h.
void DrawStep(const StepView& v, const std::vector<cv::Vec3b>& palette, int w, int h, int scale,
              cv::Mat& canvas) {
  canvas.setTo(cv::Scalar(20, 20, 20));
  if (!v.frame->rgb.empty()) {
    cv::Mat rgb(h, w, CV_8UC3, const_cast<uint8_t*>(v.frame->rgb.data())), bgr, big;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::resize(bgr, big, {w * scale, h * scale}, 0, 0, cv::INTER_NEAREST);
    big.copyTo(canvas(cv::Rect(0, 0, w * scale, h * scale)));
  }
  cv::Mat right(h, w, CV_8UC3);
  for (int i = 0; i < w * h; ++i) {
    if (v.abstraction != nullptr) {
      right.at<cv::Vec3b>(i / w, i % w) = palette[v.abstraction[i]];
    } else {
      uint8_t c[3];
      sim::LabelColour(v.frame->labels[i], c);
      right.at<cv::Vec3b>(i / w, i % w) = cv::Vec3b(c[2], c[1], c[0]);
    }
  }
  cv::Mat big;
  cv::resize(right, big, {w * scale, h * scale}, 0, 0, cv::INTER_NEAREST);
  big.copyTo(canvas(cv::Rect(w * scale, 0, w * scale, h * scale)));
  char text[200];
  std::snprintf(text, sizeof(text), "%s  %.1f km/h  steer %+.2f thr %.2f brk %.2f  t %.1f s",
                sim::CommandName(v.world->command()), v.world->ego().speed_mps * 3.6,
                v.controls.steer, v.controls.throttle, v.controls.brake, v.world->time_s());
  cv::putText(canvas, text, {8, h * scale + 26}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
}

// The summary line: what drove where, and how the episode ended.
nlohmann::json DriveJson(const DriveFlags& f, const std::string& path, const std::string& kind,
                         const proto::Episode& e) {
  return {{"model", path},
          {"abstraction", kind},
          {"perception", f.perception_path},
          {"town", f.town},
          {"weather", f.weather},
          {"density", f.density_name},
          {"route", f.route},
          {"seed", e.seed()},
          {"outcome", sim::OutcomeName(static_cast<sim::Outcome>(e.outcome()))},
          {"steps", e.steps()},
          {"distance_m", e.distance_m()},
          {"route_length_m", e.route_length_m()},
          {"red_lights", e.red_lights()},
          {"state_hash", e.state_hash()},
          {"video", f.out}};
}

// --episode-seed: the 64-bit seed as SQLite stores it (signed) or unsigned.
Result<uint64_t> ParseEpisodeSeed(const std::string& text) {
  try {
    size_t used = 0;
    const bool negative = !text.empty() && text[0] == '-';
    const uint64_t v =
        negative ? static_cast<uint64_t>(std::stoll(text, &used)) : std::stoull(text, &used);
    if (used == text.size()) return v;
  } catch (const std::exception&) {
  }
  return Status::InvalidArgument("--episode-seed " + text +
                                 ": not a 64-bit integer; copy the seed column of the study "
                                 "file's episodes table (vabs export DB --episodes)");
}

// One CSV row per step: the ego, the policy's controls, and the expert's decision in the same
// state (an expert that rides along: its PID and yellow-light memory follow the agent's drive).
class DriveTrace {
 public:
  Status Open(const std::string& path) {
    file_ = std::fopen(path.c_str(), "w");
    if (file_ == nullptr) return Status::Unavailable("--trace " + path + ": cannot write it");
    std::fprintf(file_,
                 "step,x_m,y_m,speed_mps,command,steer,throttle,brake,target_speed_mps,"
                 "expert_steer,expert_throttle,expert_brake,expert_target_speed_mps,"
                 "expert_reason,lead_gap_m\n");
    return Status::Ok();
  }
  void Add(const StepView& v) {
    if (file_ == nullptr) return;
    const sim::World& w = *v.world;
    const sim::Controls e = expert_.Act(w);
    std::fprintf(
        file_, "%lld,%.2f,%.2f,%.3f,%d,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%s,%.2f\n",
        static_cast<long long>(w.step_count()), w.ego().pose.position.x, w.ego().pose.position.y,
        w.ego().speed_mps, static_cast<int>(w.command()), v.controls.steer, v.controls.throttle,
        v.controls.brake, v.controls.target_speed_mps, e.steer, e.throttle, e.brake,
        expert_.target_speed_mps(), sim::ExpertReasonName(expert_.reason()), expert_.lead_gap_m());
  }
  Status Close() {
    if (file_ == nullptr) return Status::Ok();
    const bool ok = std::ferror(file_) == 0;
    const bool closed = std::fclose(file_) == 0;
    file_ = nullptr;
    return ok && closed ? Status::Ok() : Status::Unavailable("--trace: a write failed");
  }
  ~DriveTrace() {
    if (file_ != nullptr) std::fclose(file_);
  }

 private:
  std::FILE* file_ = nullptr;
  sim::Expert expert_;
};

}  // namespace

int RunDriveCommand(int argc, char** argv) {
  CLI::App app{
      "Drive one NoCrash episode with a trained policy and record it (MJPEG AVI): "
      "RGB | abstraction | command, speed, controls"};
  DriveFlags f;
  AddDriveFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;

  if (fs::path(f.out).extension() != ".avi") {
    return Fail(
        Status::InvalidArgument("--out " + f.out + ": vabs writes MJPEG AVI; name it .avi"));
  }
  std::string path = f.model;
  if (fs::is_directory(path)) path += "/policy.ckpt";
  const std::string store_root = fs::path(path).parent_path().parent_path().string();
  auto density = sim::ParseDensity(f.density_name);
  if (!density.ok()) return Fail(density.status());
  uint64_t episode_seed = EvalEpisodeSeed(f.seed, f.route, f.weather, *density);
  if (!f.episode_seed.empty()) {
    auto parsed = ParseEpisodeSeed(f.episode_seed);
    if (!parsed.ok()) return Fail(parsed.status());
    episode_seed = *parsed;
  }
  SetComputeThreads(f.threads);
  auto agent = LoadAgent(path, store_root);
  if (!agent.ok()) return Fail(agent.status());
  if (!f.perception_path.empty()) {
    if (Status s = AttachPerception(*agent, f.perception_path); !s.ok()) return Fail(s);
  }
  const PolicyAbstraction& abs = agent->policy->abstraction();
  const auto palette = AbstractionPalette(abs);

  const int w = agent->policy->width(), h = agent->policy->height(), scale = f.scale;
  // vabs writes its AVIs itself (sim/mjpeg_avi.h: OpenCV 4.6's MJPEG encoder drops bytes).
  sim::MjpegAviWriter video;
  const cv::Size size(2 * w * scale, h * scale + 40);
  if (Status s = video.Open(f.out, size.width, size.height, 0.1); !s.ok()) return Fail(s);
  Status write_status;
  DriveTrace trace;
  if (!f.trace.empty()) {
    if (Status s = trace.Open(f.trace); !s.ok()) return Fail(s);
  }
  EvalOptions options;
  options.town = f.town;
  options.density = *density;
  options.max_batch = 1;
  options.always_rgb = true;
  options.on_step = [&](const StepView& v) {
    cv::Mat canvas(size, CV_8UC3);
    DrawStep(v, palette, w, h, scale, canvas);
    if (write_status.ok()) write_status = video.Write(canvas.data, canvas.step);
    trace.Add(v);
  };
  const std::vector<EvalEpisode> episodes = {{f.route, f.weather, episode_seed}};
  std::vector<proto::Episode> rows;
  try {
    auto r = RunClosedLoop(*agent->policy, agent->perception.get(), episodes, options);
    if (!r.ok()) return Fail(r.status());
    rows = *r;
  } catch (const std::exception& e) {
    return Fail(Status::Internal(std::string("drive: ") + e.what()));
  }
  if (!write_status.ok()) return Fail(write_status);
  if (Status s = video.Close(); !s.ok()) return Fail(s);
  if (Status s = trace.Close(); !s.ok()) return Fail(s);
  std::printf("%s\n", DriveJson(f, path, abs.kind, rows[0]).dump().c_str());
  return 0;
}

}  // namespace vabs::jobs
