// Job kind names and versions. Changing a kind's behaviour means bumping its version here,
// which changes every key of that kind, so stale results are never reused.
#include "shared/job_kinds.h"

namespace vabs {

const std::vector<JobKindInfo>& AllJobKinds() {
  static const std::vector<JobKindInfo> kKinds = {
      {proto::NOOP, "noop", 1},
      {proto::SLEEP, "sleep", 1},
      {proto::FAIL, "fail", 1},
      {proto::CRASH, "crash", 1},
      {proto::HASH_CHAIN, "hash_chain", 1},
      {proto::COLLECT, "collect", 11},  // 11: control_waits/, the waits the control set leaves out (the control set unchanged); 10: samples carry the expert's target speed (shard version 3); 9: samples carry the expert's reason and lead gap (shard version 2); 4: start hold recorded, waits thinned; 5: pedestrians never walk into the ego; 6: waits thinned to 1 in 30 after 0.2 s; 7: side-camera correction in our steer units; 8: weathers after CARLA's presets, perception images from three cameras every 3 s
      {proto::TRAIN_PERCEPTION, "train_perception", 7},  // 7: Standard: two blocks a stage (0-2-2-2); 6: Hybrid: the detector on an encoder of its own; coarse polygons of thin regions keep their area; 5: a wet ground's glaze and a low sun's glint in the augmentation; 2: photometric augmentation spanning the weathers; metrics per weather and camera; 3: saturation and hue; 4: the loss on contiguous seg logits (same arithmetic, other rounding)
      {proto::ABSTRACT, "abstract", 4},  // 4: abstraction_waits/ beside the abstraction; 3: samples carry the expert's target speed (shard version 3); 2: per-class IoU of the abstraction on the control set
      {proto::TRAIN_POLICY, "train_policy", 5},  // 5: rgb_augment draws the glaze and glint too; 4: a speed-control policy's target speed from a conv tower of its own; 3: a speed-control policy's target-speed head also trains on the waits, and is fitted again on the final features; 2: the last feature map flattened, not pooled
      {proto::EVALUATE, "evaluate", 6},  // 6: the folded convolutions through oneDNN directly, their ReLUs and skips fused; 5: BatchNorms folded into the convolutions for driving; 4: the policy's inference the same for a sample in any batch (CilrsNetImpl::Drive); 2: pedestrians never walk into a standing ego; 3: weathers after CARLA's presets, a privileged policy on another variant's perception
  };
  return kKinds;
}

const JobKindInfo& GetJobKind(proto::JobKind kind) {
  for (const auto& info : AllJobKinds()) {
    if (info.kind == kind) return info;
  }
  VABS_CHECK(false && "unregistered job kind");
  return AllJobKinds().front();
}

int64_t DefaultMaxJobSeconds(proto::JobKind kind) {
  constexpr int64_t kHour = 3600;
  switch (kind) {
    case proto::NOOP:
    case proto::FAIL:
    case proto::CRASH:
      return 10 * 60;
    case proto::SLEEP:
    case proto::HASH_CHAIN:
      return kHour;
    case proto::COLLECT:
    case proto::ABSTRACT:
      return 6 * kHour;
    case proto::EVALUATE:
      return 12 * kHour;
    case proto::TRAIN_PERCEPTION:
    case proto::TRAIN_POLICY:
      return 72 * kHour;
    default:
      return 24 * kHour;  // a kind added without a default of its own
  }
}

Result<proto::JobKind> JobKindFromName(const std::string& name) {
  std::string names;
  for (const auto& info : AllJobKinds()) {
    if (name == info.name) return info.kind;
    names += names.empty() ? "" : ", ";
    names += info.name;
  }
  return Status::InvalidArgument("unknown job kind \"" + name + "\"; known kinds: " + names);
}

}  // namespace vabs
