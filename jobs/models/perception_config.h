// The architecture of a perception network and its JSON form in the model file (the config
// block of the checkpoint envelope, kind "perception"). Torch-free: the train job, the bench and
// the tools build configs without seeing the network.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "shared/proto/common.pb.h"
#include "shared/status.h"

namespace vabs::jobs {

inline constexpr char kPerceptionModelKind[] = "perception";

// The detector's classes (Hybrid), in the order of its heatmap channels; their ids in the
// SIX set are 2 + index (vehicle, pedestrian, green light, red light).
inline constexpr int kDetectorClasses = 4;
inline constexpr int kFirstThingId = 2;

struct PerceptionNetConfig {
  std::string kind = "standard";         // "standard" | "hybrid"
  proto::ClassSet classes = proto::SIX;  // the abstraction's class set (hybrid: SIX)
  int width = 200, height = 88;          // the image size it runs at (multiples of 16 help)
  // Segmentation outputs besides the extra "outside the class set" channel: K for Standard,
  // 2 (road, lane marking) for Hybrid.
  int seg_classes = 6;
  // Encoder stages at strides 2, 4, 8, 16: channel widths and basic blocks per stage (stage 0
  // is the stride-2 stem conv plus blocks[0] blocks).
  std::vector<int> widths = {16, 32, 48, 64};
  std::vector<int> blocks = {0, 1, 1, 1};
  int decoder_channels = 32;  // FPN channels at stride 4 (half that at stride 2)
  bool detector = false;      // Hybrid: CenterNet heads at stride 4
  // Hybrid: the heads sit on an encoder of their own, not on the segmentation's. Sharing one
  // encoder cost the segmentation most of its driving quality (docs/experiments.md). Model
  // files written without the field share.
  bool detector_encoder = false;
  // That encoder's stage widths and decoder channels (its blocks are the segmentation's). A
  // box at stride 4 needs less than a per-pixel boundary: narrower than the segmentation's.
  std::vector<int> detector_widths = {8, 16, 24, 32};
  int detector_decoder_channels = 16;
  float paint_threshold = 0.3f;                        // Hybrid: detections at or above are painted
  nlohmann::json training = nlohmann::json::object();  // seeds, budget, timings (free form)

  int num_classes() const;  // K of the abstraction's output (hybrid: 6)
};

// The default network of a variant at a resolution. The quick study's budget is measured with
// it: widths 16-32-48-64, decoder 32; blocks 0-2-2-2 for Standard, 0-1-1-1 for Hybrid (and its
// detector's encoder).
PerceptionNetConfig DefaultPerceptionConfig(const std::string& kind, proto::ClassSet classes,
                                            int width, int height);

// InvalidArgument naming the bad field.
Status CheckPerceptionConfig(const PerceptionNetConfig& c);

std::string PerceptionConfigJson(const PerceptionNetConfig& c);
// Corruption naming `source` on malformed or inconsistent JSON.
Result<PerceptionNetConfig> ParsePerceptionConfig(const std::string& json_text,
                                                  const std::string& source);

}  // namespace vabs::jobs
