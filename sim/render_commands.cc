// `vabs sim render` (one camera frame: RGB | colourised labels | boxes, as a PNG) and
// `vabs sim video` (an episode as an AVI with the command and controls overlaid).
#include "sim/render_commands.h"

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sim/camera.h"
#include "sim/nocrash.h"
#include "sim/scene.h"
#include "sim/weather.h"
#include "sim/world.h"

namespace vabs::sim {
namespace {

int Fail(const char* cmd, const Status& s) {
  std::fprintf(stderr, "vabs sim %s: %s\n", cmd, s.ToString().c_str());
  return s.code() == StatusCode::kInvalidArgument || s.code() == StatusCode::kNotFound ? 2 : 1;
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
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// An MJPEG AVI written frame by frame: each frame a JPEG from libjpeg (cv::imencode), in a
// RIFF AVI with an idx1 index. OpenCV 4.6's own MJPEG writer (CAP_OPENCV_MJPEG) drops the last
// 4 bytes of a frame whose entropy-coded data ends on a 32-bit boundary (about 1 frame in 32;
// fixed upstream in OpenCV 4.9, PR #24209), which libjpeg reports as "premature end of data
// segment"; this writer stores each JPEG whole.
class MjpegAviWriter {
 public:
  ~MjpegAviWriter() {
    if (file_ != nullptr) std::fclose(file_);
  }

  Status Open(const std::string& path, int width, int height, double frame_s) {
    path_ = path;
    file_ = std::fopen(path.c_str(), "wb");
    if (file_ == nullptr) {
      return Status::Unavailable("cannot open " + path +
                                 " for writing; check that its folder exists and is writable");
    }
    width_ = width;
    height_ = height;
    us_per_frame_ = static_cast<uint32_t>(std::lround(frame_s * 1e6));
    WriteHeaders(0, 0);
    movi_at_ = std::ftell(file_) - 4;  // the "movi" fourcc: idx1 offsets count from it
    return Check();
  }

  Status Write(const cv::Mat& bgr) {
    std::vector<uint8_t> jpeg;
    if (!cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90})) {
      return Status::Internal("JPEG encoding of frame " + std::to_string(index_.size()) +
                              " failed");
    }
    index_.push_back({static_cast<uint32_t>(std::ftell(file_) - movi_at_),
                      static_cast<uint32_t>(jpeg.size())});
    Chunk("00dc", jpeg.data(), jpeg.size());
    max_frame_ = std::max<uint32_t>(max_frame_, static_cast<uint32_t>(jpeg.size()));
    return Check();
  }

  // Writes the index and the sizes and frame count into the headers.
  Status Close() {
    if (file_ == nullptr) return Status::Ok();
    const long movi_end = std::ftell(file_);
    std::vector<uint8_t> idx;
    for (const auto& [offset, size] : index_) {
      Append(idx, "00dc");
      Append32(idx, 0x10);  // AVIIF_KEYFRAME: every MJPEG frame is one
      Append32(idx, offset);
      Append32(idx, size);
    }
    Chunk("idx1", idx.data(), idx.size());
    const long end = std::ftell(file_);
    std::fseek(file_, 0, SEEK_SET);
    WriteHeaders(static_cast<uint32_t>(end - 8), static_cast<uint32_t>(movi_end - movi_at_));
    Status s = Check();
    if (std::fclose(file_) != 0 && s.ok()) s = Status::Unavailable("cannot finish " + path_);
    file_ = nullptr;
    return s;
  }

 private:
  static void Append(std::vector<uint8_t>& b, const char* fourcc) { b.insert(b.end(), fourcc, fourcc + 4); }
  static void Append32(std::vector<uint8_t>& b, uint32_t v) {
    for (int i = 0; i < 4; ++i) b.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  static void Append16(std::vector<uint8_t>& b, uint16_t v) {
    b.push_back(static_cast<uint8_t>(v));
    b.push_back(static_cast<uint8_t>(v >> 8));
  }

  void Chunk(const char* fourcc, const uint8_t* data, size_t size) {
    std::vector<uint8_t> head;
    Append(head, fourcc);
    Append32(head, static_cast<uint32_t>(size));
    std::fwrite(head.data(), 1, head.size(), file_);
    std::fwrite(data, 1, size, file_);
    if (size % 2 == 1) std::fputc(0, file_);  // RIFF chunks are word aligned
  }

  // RIFF 'AVI ' { LIST hdrl { avih, LIST strl { strh, strf } }, LIST movi ... }. Sizes are 0
  // while open and patched by Close().
  void WriteHeaders(uint32_t riff_size, uint32_t movi_size) {
    const uint32_t frames = static_cast<uint32_t>(index_.size());
    std::vector<uint8_t> avih;
    Append32(avih, us_per_frame_);
    Append32(avih, 0);           // max bytes per second (unknown)
    Append32(avih, 0);           // padding granularity
    Append32(avih, 0x10);        // AVIF_HASINDEX
    Append32(avih, frames);
    Append32(avih, 0);           // initial frames
    Append32(avih, 1);           // streams
    Append32(avih, max_frame_);  // suggested buffer size
    Append32(avih, static_cast<uint32_t>(width_));
    Append32(avih, static_cast<uint32_t>(height_));
    for (int i = 0; i < 4; ++i) Append32(avih, 0);
    std::vector<uint8_t> strh;
    Append(strh, "vids");
    Append(strh, "MJPG");
    Append32(strh, 0);  // flags
    Append16(strh, 0);  // priority
    Append16(strh, 0);  // language
    Append32(strh, 0);  // initial frames
    Append32(strh, us_per_frame_);  // scale / rate = seconds per frame
    Append32(strh, 1000000);
    Append32(strh, 0);  // start
    Append32(strh, frames);
    Append32(strh, max_frame_);
    Append32(strh, 0xFFFFFFFFu);  // quality: default
    Append32(strh, 0);            // sample size: varies
    Append16(strh, 0);
    Append16(strh, 0);
    Append16(strh, static_cast<uint16_t>(width_));
    Append16(strh, static_cast<uint16_t>(height_));
    std::vector<uint8_t> strf;  // BITMAPINFOHEADER
    Append32(strf, 40);
    Append32(strf, static_cast<uint32_t>(width_));
    Append32(strf, static_cast<uint32_t>(height_));
    Append16(strf, 1);   // planes
    Append16(strf, 24);  // bits per pixel
    Append(strf, "MJPG");
    Append32(strf, static_cast<uint32_t>(width_ * height_ * 3));
    for (int i = 0; i < 4; ++i) Append32(strf, 0);
    std::vector<uint8_t> strl;
    Append(strl, "strl");
    auto sub = [](std::vector<uint8_t>& into, const char* fourcc, const std::vector<uint8_t>& body) {
      Append(into, fourcc);
      Append32(into, static_cast<uint32_t>(body.size()));
      into.insert(into.end(), body.begin(), body.end());
    };
    sub(strl, "strh", strh);
    sub(strl, "strf", strf);
    std::vector<uint8_t> hdrl;
    Append(hdrl, "hdrl");
    sub(hdrl, "avih", avih);
    sub(hdrl, "LIST", strl);
    std::vector<uint8_t> out;
    Append(out, "RIFF");
    Append32(out, riff_size);
    Append(out, "AVI ");
    sub(out, "LIST", hdrl);
    Append(out, "LIST");
    Append32(out, movi_size);
    Append(out, "movi");
    std::fwrite(out.data(), 1, out.size(), file_);
  }

  Status Check() const {
    if (std::ferror(file_) != 0) return Status::Unavailable("cannot write " + path_ + " (disk full?)");
    return Status::Ok();
  }

  std::string path_;
  std::FILE* file_ = nullptr;
  int width_ = 0, height_ = 0;
  uint32_t us_per_frame_ = 100000, max_frame_ = 0;
  long movi_at_ = 0;
  std::vector<std::pair<uint32_t, uint32_t>> index_;  // (offset from "movi", size) per frame
};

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
    if (Status s = writer.Write(img); !s.ok()) return Fail("video", s);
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
