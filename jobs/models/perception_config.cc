#include "jobs/models/perception_config.h"

#include <algorithm>

#include "jobs/dataset/annotation.h"

namespace vabs::jobs {

int PerceptionNetConfig::num_classes() const { return kind == "hybrid" ? 6 : ClassCount(classes); }

PerceptionNetConfig DefaultPerceptionConfig(const std::string& kind, proto::ClassSet classes,
                                            int width, int height) {
  PerceptionNetConfig c;
  c.kind = kind;
  c.width = width;
  c.height = height;
  if (kind == "hybrid") {
    c.classes = proto::SIX;
    c.seg_classes = 2;
    c.detector = true;
    c.detector_encoder = true;
  } else {
    c.classes = classes;
    c.seg_classes = ClassCount(classes);
    // Two blocks a stage from stride 4 on. With one, Standard segmented the unseen wet sunsets
    // of Town02 worse and the privileged policies drove a quarter fewer routes on its output;
    // Hybrid's segmentation, bounded by its coarse labels, gained nothing from them
    // (docs/experiments.md).
    c.blocks = {0, 2, 2, 2};
  }
  return c;
}

Status CheckPerceptionConfig(const PerceptionNetConfig& c) {
  if (c.kind != "standard" && c.kind != "hybrid") {
    return Status::InvalidArgument("perception kind \"" + c.kind +
                                   "\" is unknown; use standard or hybrid");
  }
  if (c.width < 16 || c.height < 16 || c.width > 4096 || c.height > 4096) {
    return Status::InvalidArgument("perception image size " + std::to_string(c.width) + "×" +
                                   std::to_string(c.height) + " is out of range (16..4096)");
  }
  if (c.widths.size() != 4 || c.blocks.size() != 4) {
    return Status::InvalidArgument("perception encoder needs 4 stage widths and block counts");
  }
  for (size_t i = 0; i < 4; ++i) {
    if (c.widths[i] < 1 || c.widths[i] > 1024 || c.blocks[i] < (i == 0 ? 0 : 1) ||
        c.blocks[i] > 8) {
      return Status::InvalidArgument("perception encoder stage " + std::to_string(i) +
                                     ": width 1..1024 and 1..8 blocks (stage 0: 0..8)");
    }
  }
  if (c.decoder_channels < 2 || c.decoder_channels > 1024) {
    return Status::InvalidArgument("perception decoder_channels must be 2..1024");
  }
  if (c.detector_encoder) {
    if (c.detector_widths.size() != 4 ||
        std::any_of(c.detector_widths.begin(), c.detector_widths.end(),
                    [](int w) { return w < 1 || w > 1024; }) ||
        c.detector_decoder_channels < 2 || c.detector_decoder_channels > 1024) {
      return Status::InvalidArgument(
          "perception detector encoder needs 4 stage widths 1..1024 and decoder_channels "
          "2..1024");
    }
  }
  const int k = ClassCount(c.classes);
  if (k == 0) return Status::InvalidArgument("perception class set is unspecified");
  if (c.kind == "standard" && (c.seg_classes != k || c.detector || c.detector_encoder)) {
    return Status::InvalidArgument("a standard perception net segments its K classes, no detector");
  }
  if (c.kind == "hybrid" && (c.seg_classes != 2 || !c.detector || c.classes != proto::SIX)) {
    return Status::InvalidArgument(
        "a hybrid perception net segments road and lane marking and "
        "detects the four thing classes (SIX set)");
  }
  return Status::Ok();
}

std::string PerceptionConfigJson(const PerceptionNetConfig& c) {
  nlohmann::json j = {{"kind", c.kind},
                      {"classes", static_cast<int>(c.classes)},
                      {"class_names", ClassNames(c.classes)},
                      {"width", c.width},
                      {"height", c.height},
                      {"seg_classes", c.seg_classes},
                      {"widths", c.widths},
                      {"blocks", c.blocks},
                      {"decoder_channels", c.decoder_channels},
                      {"detector", c.detector},
                      {"paint_threshold", c.paint_threshold},
                      {"training", c.training}};
  if (c.detector_encoder) {  // written only where set: older model files stay as they were
    j["detector_encoder"] = true;
    j["detector_widths"] = c.detector_widths;
    j["detector_decoder_channels"] = c.detector_decoder_channels;
  }
  return j.dump(1);
}

Result<PerceptionNetConfig> ParsePerceptionConfig(const std::string& json_text,
                                                  const std::string& source) {
  PerceptionNetConfig c;
  try {
    const auto j = nlohmann::json::parse(json_text);
    c.kind = j.at("kind").get<std::string>();
    c.classes = static_cast<proto::ClassSet>(j.at("classes").get<int>());
    c.width = j.at("width").get<int>();
    c.height = j.at("height").get<int>();
    c.seg_classes = j.at("seg_classes").get<int>();
    c.widths = j.at("widths").get<std::vector<int>>();
    c.blocks = j.at("blocks").get<std::vector<int>>();
    c.decoder_channels = j.at("decoder_channels").get<int>();
    c.detector = j.at("detector").get<bool>();
    c.detector_encoder = j.value("detector_encoder", false);
    if (c.detector_encoder) {
      c.detector_widths = j.at("detector_widths").get<std::vector<int>>();
      c.detector_decoder_channels = j.at("detector_decoder_channels").get<int>();
    }
    c.paint_threshold = j.at("paint_threshold").get<float>();
    if (j.contains("training")) c.training = j.at("training");
  } catch (const std::exception& e) {
    return Status::Corruption(source + ": perception config does not parse (" + e.what() + ")");
  }
  if (Status s = CheckPerceptionConfig(c); !s.ok()) {
    return Status::Corruption(source + ": " + s.message());
  }
  return c;
}

}  // namespace vabs::jobs
