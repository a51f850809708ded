// `vabs sim weathers`: the look of every weather, measured over a fixed set of frames of both
// towns at the study resolutions (road luma, lane-marking and sidewalk contrast, mean colour),
// and optionally one picture of all 15 weathers side by side.
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "sim/render_commands.h"
#include "sim/town.h"
#include "sim/weather.h"
#include "sim/weather_contrast.h"
#include "shared/exit_code.h"

namespace vabs::sim {
namespace {

int Fail(const Status& s) {
  std::fprintf(stderr, "vabs sim weathers: %s\n", s.ToString().c_str());
  return ExitCodeOf(s);
}

double Round1(double v) { return std::round(v * 10) / 10; }

// Every weather rendered at the first probe pose of each town, 5 columns × 3 rows per town,
// each tile captioned with its id and name.
Status WriteMontage(const std::string& path, int width, int height, int scale) {
  std::vector<cv::Mat> rows;
  for (const char* town_name : {"Town01", "Town02"}) {
    WeatherProbe probe;
    probe.town = town_name;
    probe.routes = 1;
    probe.per_route = 1;
    probe.width = width;
    probe.height = height;
    VABS_ASSIGN_OR_RETURN(std::vector<Pose2D> poses, ProbePoses(probe));
    VABS_ASSIGN_OR_RETURN(std::shared_ptr<const Town> town, LoadTown(town_name));
    const StaticScene scene = BuildStaticScene(*town);
    Renderer renderer;
    Frame frame;
    std::vector<cv::Mat> tiles;
    for (int w = 0; w < kNumWeathers; ++w) {
      RenderOptions options;
      options.weather = w;
      options.seed = 1;
      VABS_RETURN_IF_ERROR(renderer.Render(scene, DynamicScene{}, poses.at(0),
                                           FrontCamera(width, height), options, &frame));
      cv::Mat rgb(frame.height, frame.width, CV_8UC3, frame.rgb.data()), bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      cv::resize(bgr, bgr, cv::Size(), scale, scale, cv::INTER_NEAREST);
      cv::Mat tile(bgr.rows + 18, bgr.cols, CV_8UC3, cv::Scalar(255, 255, 255));
      bgr.copyTo(tile(cv::Rect(0, 18, bgr.cols, bgr.rows)));
      const std::string caption =
          std::string(town_name) + " " + std::to_string(w) + " " + std::string(WeatherName(w));
      cv::putText(tile, caption, cv::Point(3, 13), cv::FONT_HERSHEY_SIMPLEX, 0.42,
                  cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
      cv::copyMakeBorder(tile, tile, 2, 2, 2, 2, cv::BORDER_CONSTANT, cv::Scalar(255, 255, 255));
      tiles.push_back(tile);
    }
    for (int r = 0; r < 3; ++r) {
      cv::Mat row;
      cv::hconcat(std::vector<cv::Mat>(tiles.begin() + 5 * r, tiles.begin() + 5 * r + 5), row);
      rows.push_back(row);
    }
  }
  cv::Mat out;
  cv::vconcat(rows, out);
  const bool jpeg = path.size() > 4 && (path.substr(path.size() - 4) == ".jpg" ||
                                        path.substr(path.size() - 5) == ".jpeg");
  const std::vector<int> params = jpeg ? std::vector<int>{cv::IMWRITE_JPEG_QUALITY, 80}
                                       : std::vector<int>{cv::IMWRITE_PNG_COMPRESSION, 9};
  if (!cv::imwrite(path, out, params)) {
    return Status::Unavailable("cannot write " + path + "; check the directory exists");
  }
  return Status::Ok();
}

}  // namespace

int RunSimWeathersCommand(int argc, char** argv) {
  CLI::App app{
      "Measure how every weather looks over a fixed set of frames of both towns (road luma, "
      "lane-marking and sidewalk contrast against the road, mean colour), at the study "
      "resolutions"};
  app.option_defaults()->always_capture_default();
  std::vector<std::string> sizes = {"100x44", "200x88"};
  int routes = 8, per_route = 3;
  std::string montage;
  int montage_scale = 2;
  bool json = false;
  app.add_option("--sizes", sizes, "image sizes WxH (the quick study's and the CILRS crop)");
  app.add_option("--routes", routes, "NoCrash routes per town to take frames from")
      ->check(CLI::Range(1, 25));
  app.add_option("--per-route", per_route, "frames per route (every 4 s of expert driving)")
      ->check(CLI::Range(1, 20));
  app.add_option(
      "--montage", montage,
      "also write a picture (.png or .jpg) of all 15 weathers side by side (both towns, 200x88)");
  app.add_option("--montage-scale", montage_scale, "upscale factor of the montage tiles")
      ->check(CLI::Range(1, 8));
  app.add_flag("--json", json, "one JSON line per (town, size, weather)");
  if (int rc = ParseFlags(app, argc, argv); rc >= 0) return rc;
  std::vector<int> all;
  for (int w = 0; w < kNumWeathers; ++w) all.push_back(w);
  std::vector<std::pair<int, int>> dims;
  for (const std::string& size : sizes) {
    int w = 0, h = 0;
    char rest = 0;
    if (std::sscanf(size.c_str(), "%dx%d%c", &w, &h, &rest) != 2 || w < 16 || h < 16 || w > 2048 ||
        h > 2048) {
      return Fail(Status::InvalidArgument("--sizes " + size +
                                          ": use WIDTHxHEIGHT, each 16..2048, e.g. 100x44"));
    }
    dims.emplace_back(w, h);
  }
  if (!json) {
    std::printf("%-7s %-7s %2s %-16s %5s %9s %11s %15s %17s\n", "town", "size", "id", "weather",
                "sun", "road", "lane-road", "sidewalk-road", "mean RGB");
  }
  for (size_t d = 0; d < dims.size(); ++d) {
    const auto [w, h] = dims[d];
    const std::string& size = sizes[d];
    for (const char* town : {"Town01", "Town02"}) {
      WeatherProbe probe;
      probe.town = town;
      probe.routes = routes;
      probe.per_route = per_route;
      probe.width = w;
      probe.height = h;
      auto looks = MeasureWeathers(probe, all);
      if (!looks.ok()) return Fail(looks.status());
      for (const WeatherLook& l : *looks) {
        if (json) {
          nlohmann::json j = {{"town", town},
                              {"width", w},
                              {"height", h},
                              {"weather", l.weather},
                              {"name", l.name},
                              {"sun_elevation_deg", l.sun_elevation_deg},
                              {"frames", l.frames},
                              {"road_luma", Round1(l.road_luma)},
                              {"lane_minus_road", Round1(l.lane_minus_road)},
                              {"sidewalk_minus_road", Round1(l.sidewalk_minus_road)},
                              {"mean_rgb", {Round1(l.mean_r), Round1(l.mean_g), Round1(l.mean_b)}}};
          std::printf("%s\n", j.dump().c_str());
        } else {
          std::printf("%-7s %-7s %2d %-16s %4.0f° %9.1f %11.1f %15.1f   %4.0f %4.0f %4.0f\n", town,
                      size.c_str(), l.weather, l.name.c_str(), l.sun_elevation_deg, l.road_luma,
                      l.lane_minus_road, l.sidewalk_minus_road, l.mean_r, l.mean_g, l.mean_b);
        }
      }
    }
  }
  if (!montage.empty()) {
    if (Status s = WriteMontage(montage, 200, 88, montage_scale); !s.ok()) return Fail(s);
    if (!json) std::printf("wrote %s\n", montage.c_str());
  }
  return 0;
}

}  // namespace vabs::sim
