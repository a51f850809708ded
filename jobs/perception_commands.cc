#include "jobs/perception_commands.h"

#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/kinds.h"
#include "jobs/models/perception.h"
#include "shared/exit_code.h"
#include "jobs/models/perception_metrics.h"
#include "jobs/perception_frames.h"
#include "sim/camera.h"
#include "sim/classes.h"
#include "sim/weather.h"
#include "shared/command_line.h"

namespace vabs::jobs {
namespace {

int Fail(const Status& s) {
  std::fprintf(stderr, "vabs perception show: %s\n", s.ToString().c_str());
  return ExitCodeOf(s);
}

// The sim class id a reduced id of `set` stands for (FIVE shifts the ids after road).
int SimIdOf(proto::ClassSet set, uint8_t id) {
  if (id == kOutsideClassSet) return -1;
  return set == proto::FIVE && id > 0 ? id + 1 : id;
}

cv::Mat Colourise(const std::vector<uint8_t>& ids, proto::ClassSet set, int w, int h) {
  cv::Mat out(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int p = 0; p < w * h; ++p) {
    const int sim_id = SimIdOf(set, ids[p]);
    if (sim_id < 0) continue;  // outside the class set: black
    uint8_t c[3];
    sim::LabelColour(static_cast<uint8_t>(sim_id), c);
    out.data[3 * p + 0] = c[2];
    out.data[3 * p + 1] = c[1];
    out.data[3 * p + 2] = c[0];
  }
  return out;
}

proto::ClassSet SetOf(int k) {
  switch (k) {
    case 5: return proto::FIVE;
    case 7: return proto::SEVEN;
    case 14: return proto::FOURTEEN;
    default: return proto::SIX;
  }
}

int RunShow(int argc, char** argv) {
  CLI::App app{"Held-out frames as RGB | ground truth | the model's abstraction, one PNG"};
  std::string model_path, town = "Town02", out_path = "perception.png";
  std::vector<int> weathers = {10, 14};
  int frames = 3, scale = 2, skip = 0, threads = 1;
  uint64_t seed = 7;
  bool json = false;
  app.option_defaults()->always_capture_default();
  app.add_option("model", model_path, "perception.ckpt (<store>/<key>/perception.ckpt)")->required();
  app.add_option("--town", town, "Town01 or Town02");
  app.add_option("--weathers", weathers, "weathers, one per episode in turn (test: 10 14)");
  app.add_option("--frames", frames, "frames to show, one row each")->check(CLI::Range(1, 64));
  app.add_option("--skip", skip, "frames to skip first")->check(CLI::Range(0, 100000));
  app.add_option("--seed", seed, "episode seed of the frame set");
  app.add_option("--scale", scale, "upscale factor (nearest neighbour)")->check(CLI::Range(1, 16));
  app.add_option("--threads", threads, "torch threads")->check(CLI::Range(1, 256));
  app.add_option("--out", out_path, "output PNG")->required();
  app.add_flag("--json", json, "print one JSON line: per-frame pixel agreement and boxes");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  if (frames < 1 || frames > 64 || skip < 0 || scale < 1 || scale > 16) {
    return Fail(Status::InvalidArgument("--frames 1..64, --skip >= 0, --scale 1..16"));
  }
  SetComputeThreads(threads);
  auto model = PerceptionModel::Load(model_path);
  if (!model.ok()) return Fail(model.status());
  const int w = (*model)->width(), h = (*model)->height();
  const proto::ClassSet set = SetOf((*model)->num_classes());
  FrameSetSpec spec{"show", town, weathers, frames + skip, w, h, seed};
  auto rendered = RenderExpertFrames(spec);
  if (!rendered.ok()) return Fail(rendered.status());
  std::vector<cv::Mat> rows;
  nlohmann::json per_frame = nlohmann::json::array();
  const auto table = ClassReduction(set);
  for (int i = skip; i < frames + skip; ++i) {
    const Sample& s = (*rendered)[i];
    std::vector<PerceptionPrediction> pred;
    if (Status st = (*model)->Predict({s.rgb.data()}, &pred); !st.ok()) return Fail(st);
    std::vector<uint8_t> gt = s.labels;
    ReduceLabels(table, &gt);
    cv::Mat rgb(h, w, CV_8UC3, const_cast<uint8_t*>(s.rgb.data()));
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    std::vector<cv::Mat> panels = {bgr, Colourise(gt, set, w, h),
                                   Colourise(pred[0].labels, set, w, h)};
    for (auto& p : panels) cv::resize(p, p, cv::Size(), scale, scale, cv::INTER_NEAREST);
    for (const Detection& d : pred[0].detections) {  // Hybrid: outline every painted box
      if (d.score < 0.3f) continue;
      cv::rectangle(panels[2], cv::Point(int(d.x0 * scale), int(d.y0 * scale)),
                    cv::Point(int(d.x1 * scale) - 1, int(d.y1 * scale) - 1),
                    cv::Scalar(255, 255, 255), 1);
    }
    cv::Mat row;
    cv::hconcat(panels, row);
    rows.push_back(row);
    int64_t agree = 0;
    for (size_t p = 0; p < gt.size(); ++p) agree += gt[p] == pred[0].labels[p];
    per_frame.push_back({{"weather", s.weather},
                         {"episode", s.episode},
                         {"step", s.step},
                         {"pixel_agreement", double(agree) / double(gt.size())},
                         {"detections", pred[0].detections.size()}});
  }
  cv::Mat img;
  cv::vconcat(rows, img);
  if (!cv::imwrite(out_path, img, {cv::IMWRITE_PNG_COMPRESSION, 9})) {
    return Fail(Status::Unavailable("cannot write " + out_path +
                                    "; check the directory exists and is writable"));
  }
  if (json) {
    nlohmann::json j = {{"model", model_path}, {"kind", (*model)->kind()}, {"town", town},
                        {"out", out_path},     {"frames", per_frame}};
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("wrote %s (%d frames of %s: RGB | ground truth | %s abstraction)\n",
                out_path.c_str(), frames, town.c_str(), (*model)->kind().c_str());
  }
  return 0;
}

}  // namespace

int RunPerceptionCommand(int argc, char** argv) {
  if (argc >= 2 && std::string(argv[1]) == "show") {
    std::string name = "vabs perception show";  // the usage line's name
    argv[1] = name.data();
    return RunShow(argc - 1, argv + 1);
  }
  std::fprintf(stderr,
               "usage: vabs perception show MODEL [--town T] [--weathers W..] [--frames N] "
               "[--out PNG] [--json]\n");
  return 2;
}

}  // namespace vabs::jobs
