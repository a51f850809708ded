// `vabs sim render` (one camera frame: RGB | colourised labels | boxes, as a PNG) and
// `vabs sim video` (an episode as an AVI with the command and controls overlaid).
#include "sim/render_commands.h"

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "sim/camera.h"
#include "sim/mjpeg_avi.h"
#include "sim/nocrash.h"
#include "sim/scene.h"
#include "sim/weather.h"
#include "sim/world.h"
#include "shared/exit_code.h"

namespace vabs::sim {
namespace {

int Fail(const char* cmd, const Status& s) {
  std::fprintf(stderr, "vabs sim %s: %s\n", cmd, s.ToString().c_str());
  return ExitCodeOf(s);
}

const char* LightName(LightState s) {
  switch (s) {
    case LightState::kGreen: return "green";
    case LightState::kYellow: return "yellow";
    case LightState::kRed: return "red";
    default: return "none";
  }
}

// An episode being driven by an agent: town, its static scene, the world.
struct Episode {
  std::shared_ptr<const Town> town;
  StaticScene scene;
  std::unique_ptr<World> world;
  AgentFn agent;
};

Result<Episode> StartEpisode(const EpisodeFlags& flags) {
  Episode e;
  VABS_ASSIGN_OR_RETURN(e.town, LoadTown(flags.town));
  VABS_ASSIGN_OR_RETURN(const Density density, ParseDensity(flags.density));
  VABS_ASSIGN_OR_RETURN(const Route route, LoadRoute(*e.town, flags.route));
  VABS_ASSIGN_OR_RETURN(World world, World::Create(e.town, density, flags.seed, route));
  e.world = std::make_unique<World>(std::move(world));
  VABS_ASSIGN_OR_RETURN(e.agent, MakeAgent(flags.agent, flags.seed));
  e.scene = BuildStaticScene(*e.town);
  return e;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

Result<CameraSpec> ParseCamera(const std::string& name, int width, int height) {
  if (name == "front") return FrontCamera(width, height);
  if (name == "left") return SideCamera(30.0f, width, height);
  if (name == "right") return SideCamera(-30.0f, width, height);
  return Status::InvalidArgument("--camera " + name + ": unknown; use front, left or right");
}

Pose2D EgoPose(const World& world) {
  const Pose& p = world.ego().pose;
  return {static_cast<float>(p.position.x), static_cast<float>(p.position.y),
          static_cast<float>(p.yaw_rad)};
}

cv::Mat RgbImage(const Frame& f) {
  cv::Mat rgb(f.height, f.width, CV_8UC3, const_cast<uint8_t*>(f.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

cv::Mat LabelImage(const Frame& f) {
  cv::Mat out(f.height, f.width, CV_8UC3);
  for (int p = 0; p < f.width * f.height; ++p) {
    uint8_t c[3];
    LabelColour(f.labels[p], c);
    out.data[3 * p + 0] = c[2];
    out.data[3 * p + 1] = c[1];
    out.data[3 * p + 2] = c[0];
  }
  return out;
}

// Draws each box in its class colour (1 px at the frame's resolution, scaled after).
void DrawBoxes(const Frame& f, int scale, cv::Mat* img) {
  for (const ImageBox& b : f.boxes) {
    uint8_t c[3];
    LabelColour(b.class_id, c);
    if (b.class_id == label::kVehicle) c[0] = c[1] = 80, c[2] = 255;  // dark blue is hard to see
    cv::rectangle(*img, cv::Point(b.x0 * scale, b.y0 * scale),
                  cv::Point(b.x1 * scale - 1, b.y1 * scale - 1), cv::Scalar(c[2], c[1], c[0]),
                  std::max(1, scale / 2));
  }
}

// RGB | colourised labels | RGB with boxes, each scaled by `scale` (nearest neighbour).
cv::Mat Compose(const Frame& f, int scale, bool with_boxes_panel) {
  cv::Mat rgb = RgbImage(f), lab = LabelImage(f);
  cv::resize(rgb, rgb, cv::Size(), scale, scale, cv::INTER_NEAREST);
  cv::resize(lab, lab, cv::Size(), scale, scale, cv::INTER_NEAREST);
  std::vector<cv::Mat> panels = {rgb, lab};
  if (with_boxes_panel) {
    cv::Mat boxes = rgb.clone();
    DrawBoxes(f, scale, &boxes);
    panels.push_back(boxes);
  } else {
    DrawBoxes(f, scale, &panels[1]);
  }
  cv::Mat out;
  cv::hconcat(panels, out);
  return out;
}

nlohmann::json BoxesJson(const Frame& f) {
  nlohmann::json boxes = nlohmann::json::array();
  for (const ImageBox& b : f.boxes) {
    boxes.push_back({{"class", ClassName(static_cast<ClassId>(b.class_id))},
                     {"instance_id", b.instance_id},
                     {"light", LightName(b.light)},
                     {"box", {b.x0, b.y0, b.x1, b.y1}},
                     {"visible_px", b.visible_px},
                     {"visible_fraction", std::round(b.visible_fraction * 1000) / 1000}});
  }
  return boxes;
}

}  // namespace

int RunSimRenderCommand(int argc, char** argv) {
  CLI::App app{"Render one camera frame of an episode: RGB | colourised labels | boxes, as a PNG"};
  app.option_defaults()->always_capture_default();
  EpisodeFlags e;
  std::string camera_name = "front", out_path;
  int weather = 1, width = 200, height = 88, scale = 2;
  int64_t step = 0;
  bool json = false;
  AddEpisodeFlags(app, e);
  app.add_option("--weather", weather, "CARLA weather id (train 1,3,6,8; test 10,14)")
      ->check(CLI::Range(0, 14));
  app.add_option("--step", step, "render after this many world steps driven by --agent")
      ->check(CLI::Range(int64_t{0}, int64_t{100000}));
  app.add_option("--camera", camera_name, "front, left (+30 deg) or right (-30 deg)");
  app.add_option("--width", width, "image width (CILRS crop: 200)")->check(CLI::Range(16, 2048));
  app.add_option("--height", height, "image height (CILRS crop: 88)")->check(CLI::Range(16, 2048));
  app.add_option("--scale", scale, "upscale factor of the PNG (nearest neighbour)")
      ->check(CLI::Range(1, 16));
  app.add_option("--out", out_path, "output PNG")->required();
  app.add_flag("--json", json, "print one JSON line with the frame's boxes");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  const std::string& town_name = e.town;
  const uint64_t seed = e.seed;
  if (auto w = GetWeather(weather); !w.ok()) return Fail("render", w.status());
  auto camera = ParseCamera(camera_name, width, height);
  if (!camera.ok()) return Fail("render", camera.status());
  auto episode = StartEpisode(e);
  if (!episode.ok()) return Fail("render", episode.status());
  World& world = *episode->world;
  for (int64_t k = 0; k < step && !world.done(); ++k) world.Step(episode->agent(world));

  DynamicScene dynamic;
  BuildDynamicScene(world, episode->scene, &dynamic);
  Renderer renderer;
  Frame frame;
  RenderOptions options;
  options.weather = weather;
  options.seed = seed;
  options.step = world.step_count();
  const Status st = renderer.Render(episode->scene, dynamic, EgoPose(world), *camera, options,
                                    &frame);
  if (!st.ok()) return Fail("render", st);
  const cv::Mat img = Compose(frame, scale, /*with_boxes_panel=*/true);
  if (!cv::imwrite(out_path, img, {cv::IMWRITE_PNG_COMPRESSION, 9})) {
    return Fail("render", Status::Unavailable("cannot write " + out_path +
                                              "; check the directory exists and is writable"));
  }
  if (json) {
    nlohmann::json j = {{"town", town_name},
                        {"weather", weather},
                        {"weather_name", WeatherName(weather)},
                        {"seed", seed},
                        {"step", world.step_count()},
                        {"camera", camera_name},
                        {"width", width},
                        {"height", height},
                        {"out", out_path},
                        {"boxes", BoxesJson(frame)}};
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("wrote %s: %s %s (weather %d), step %lld, %zu boxes\n", out_path.c_str(),
                town_name.c_str(), std::string(WeatherName(weather)).c_str(), weather,
                static_cast<long long>(world.step_count()), frame.boxes.size());
  }
  return 0;
}

int RunSimVideoCommand(int argc, char** argv) {
  CLI::App app{"Record an episode as an AVI (MJPEG): RGB | labels with boxes, command and controls"};
  app.option_defaults()->always_capture_default();
  EpisodeFlags e;
  std::string out_path;
  int weather = 1, width = 200, height = 88, scale = 3;
  int64_t max_steps = 0;
  bool json = false;
  AddEpisodeFlags(app, e);
  app.add_option("--weather", weather, "CARLA weather id (train 1,3,6,8; test 10,14)")
      ->check(CLI::Range(0, 14));
  app.add_option("--width", width, "image width (CILRS crop: 200)")->check(CLI::Range(16, 2048));
  app.add_option("--height", height, "image height (CILRS crop: 88)")->check(CLI::Range(16, 2048));
  app.add_option("--scale", scale, "upscale factor of the video (nearest neighbour)")
      ->check(CLI::Range(1, 8));
  app.add_option("--max-steps", max_steps, "stop after this many steps (0: the episode's end)")
      ->check(CLI::Range(int64_t{0}, int64_t{100000}));
  app.add_option("--out", out_path, "output file: MJPEG in an AVI container, so name it .avi")
      ->required();
  app.add_flag("--json", json, "print one JSON line with the episode's outcome");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  const std::string& town_name = e.town;
  const std::string& density_name = e.density;
  const std::string& agent = e.agent;
  const int route = e.route;
  const uint64_t seed = e.seed;
  if (!EndsWith(out_path, ".avi") && !EndsWith(out_path, ".AVI")) {
    return Fail("video", Status::InvalidArgument(
                             "--out " + out_path +
                             ": vabs sim video writes MJPEG in an AVI container; give a file "
                             "name ending in .avi"));
  }
  auto episode = StartEpisode(e);
  if (!episode.ok()) return Fail("video", episode.status());
  World& world = *episode->world;
  const CameraSpec camera = FrontCamera(width, height);
  const int strip = 14 * std::max(1, scale / 2) + 8;  // text rows under the images
  const cv::Size size(2 * width * scale, height * scale + strip);
  MjpegAviWriter writer;
  if (Status s = writer.Open(out_path, size.width, size.height, kStepS); !s.ok()) {
    return Fail("video", s);
  }
  Renderer renderer;
  Frame frame;
  DynamicScene dynamic;
  RenderOptions options;
  options.weather = weather;
  options.seed = seed;
  int64_t frames = 0;
  const double font = 0.35 * std::max(1, scale / 2);
  while (!world.done() && (max_steps <= 0 || world.step_count() < max_steps)) {
    const Controls controls = episode->agent(world);
    BuildDynamicScene(world, episode->scene, &dynamic);
    options.step = world.step_count();
    const Status st = renderer.Render(episode->scene, dynamic, EgoPose(world), camera, options,
                                      &frame);
    if (!st.ok()) return Fail("video", st);
    cv::Mat panels = Compose(frame, scale, /*with_boxes_panel=*/false);
    cv::Mat img(size, CV_8UC3, cv::Scalar(0, 0, 0));
    panels.copyTo(img(cv::Rect(0, 0, panels.cols, panels.rows)));
    char text[200];
    std::snprintf(text, sizeof(text),
                  "t %5.1fs  %-11s  steer %+.2f  throttle %.2f  brake %.2f  %4.1f km/h",
                  world.time_s(), CommandName(world.command()), controls.steer,
                  controls.throttle, controls.brake, world.ego().speed_mps * 3.6);
    cv::putText(img, text, cv::Point(4, height * scale + strip - 6), cv::FONT_HERSHEY_SIMPLEX,
                font, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    if (Status s = writer.Write(img.data, img.step[0]); !s.ok()) return Fail("video", s);
    ++frames;
    world.Step(controls);
  }
  if (Status s = writer.Close(); !s.ok()) return Fail("video", s);
  nlohmann::json j = {{"town", town_name}, {"route", route},
                      {"density", density_name}, {"seed", seed},
                      {"weather", weather},      {"agent", agent},
                      {"frames", frames},        {"outcome", OutcomeName(world.outcome())},
                      {"out", out_path}};
  if (json) {
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("wrote %s: %lld frames, outcome %s\n", out_path.c_str(),
                static_cast<long long>(frames), OutcomeName(world.outcome()));
  }
  return 0;
}

}  // namespace vabs::sim
