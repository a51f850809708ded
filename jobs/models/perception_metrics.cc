#include "jobs/models/perception_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "shared/status.h"

namespace vabs::jobs {

ConfusionMatrix::ConfusionMatrix(int k) : k_(k), m_(static_cast<size_t>((k + 1) * (k + 1)), 0) {
  VABS_CHECK(k > 0);
}

void ConfusionMatrix::Add(const uint8_t* truth, const uint8_t* pred, size_t n) {
  const int k = k_;
  for (size_t i = 0; i < n; ++i) {
    const int t = std::min<int>(truth[i], k);
    const int p = std::min<int>(pred[i], k);
    ++m_[static_cast<size_t>(t * (k + 1) + p)];
  }
}

double ConfusionMatrix::IoUOf(const std::vector<int>& classes) const {
  std::vector<bool> in(static_cast<size_t>(k_ + 1), false);
  for (int c : classes) in[static_cast<size_t>(c)] = true;
  int64_t tp = 0, fp = 0, fn = 0;
  for (int t = 0; t <= k_; ++t) {
    for (int p = 0; p <= k_; ++p) {
      const int64_t v = m_[static_cast<size_t>(t * (k_ + 1) + p)];
      if (in[t] && in[p]) tp += v;
      else if (in[p]) fp += v;
      else if (in[t]) fn += v;
    }
  }
  if (tp + fp + fn == 0) return std::numeric_limits<double>::quiet_NaN();
  return double(tp) / double(tp + fp + fn);
}

double ConfusionMatrix::IoU(int c) const { return IoUOf({c}); }

double ConfusionMatrix::MeanIoU() const {
  double sum = 0;
  int n = 0;
  for (int c = 0; c < k_; ++c) {
    const double v = IoU(c);
    if (std::isnan(v)) continue;
    sum += v;
    ++n;
  }
  return n == 0 ? std::numeric_limits<double>::quiet_NaN() : sum / n;
}

void PaintDetections(const std::vector<Detection>& detections, float threshold, int width,
                     int height, uint8_t* labels) {
  // Painted first → lowest priority: a pedestrian in front of a car stays visible.
  static constexpr uint8_t kOrder[] = {4, 5, 2, 3};  // green, red, vehicle, pedestrian
  for (uint8_t cls : kOrder) {
    for (const Detection& d : detections) {
      if (d.class_id != cls || d.score < threshold) continue;
      const int x0 = std::clamp(static_cast<int>(std::lround(d.x0)), 0, width);
      const int x1 = std::clamp(static_cast<int>(std::lround(d.x1)), 0, width);
      const int y0 = std::clamp(static_cast<int>(std::lround(d.y0)), 0, height);
      const int y1 = std::clamp(static_cast<int>(std::lround(d.y1)), 0, height);
      for (int y = y0; y < y1; ++y) {
        std::fill(labels + static_cast<size_t>(y) * width + x0,
                  labels + static_cast<size_t>(y) * width + x1, cls);
      }
    }
  }
}

bool CountsAsTruth(const SampleBox& b) {
  return b.x1 >= b.x0 + 3 && b.y1 >= b.y0 + 3 && b.visible_fraction >= 0.25f;
}

double BoxIoU(float ax0, float ay0, float ax1, float ay1, float bx0, float by0, float bx1,
              float by1) {
  const float iw = std::max(0.0f, std::min(ax1, bx1) - std::max(ax0, bx0));
  const float ih = std::max(0.0f, std::min(ay1, by1) - std::max(ay0, by0));
  const double inter = double(iw) * ih;
  const double uni = double(ax1 - ax0) * (ay1 - ay0) + double(bx1 - bx0) * (by1 - by0) - inter;
  return uni <= 0 ? 0.0 : inter / uni;
}

double AveragePrecision(std::vector<ScoredBox> detections, const std::vector<TruthBox>& truth,
                        double iou_threshold) {
  int64_t positives = 0;
  for (const auto& t : truth) positives += !t.ignore;
  if (positives == 0) return std::numeric_limits<double>::quiet_NaN();
  std::stable_sort(detections.begin(), detections.end(),
                   [](const ScoredBox& a, const ScoredBox& b) { return a.score > b.score; });
  std::vector<bool> taken(truth.size(), false);
  std::vector<double> precision, recall;
  int64_t tp = 0, fp = 0;
  for (const ScoredBox& d : detections) {
    // The best-overlapping untaken truth box of the same image; counted truth first.
    int best = -1;
    double best_iou = iou_threshold;
    bool best_ignored = true;
    for (size_t i = 0; i < truth.size(); ++i) {
      const TruthBox& t = truth[i];
      if (t.image != d.image || taken[i]) continue;
      const double iou = BoxIoU(d.x0, d.y0, d.x1, d.y1, t.x0, t.y0, t.x1, t.y1);
      if (iou < iou_threshold) continue;
      const bool better = (best_ignored && !t.ignore) || (best_ignored == t.ignore && iou > best_iou);
      if (best < 0 || better) {
        best = static_cast<int>(i);
        best_iou = iou;
        best_ignored = t.ignore;
      }
    }
    if (best >= 0 && truth[best].ignore) continue;  // a detection of an ignored box: neutral
    if (best >= 0) {
      taken[best] = true;
      ++tp;
    } else {
      ++fp;
    }
    precision.push_back(double(tp) / double(tp + fp));
    recall.push_back(double(tp) / double(positives));
  }
  // Area under the precision envelope (precision made monotone from the right).
  double ap = 0, prev_recall = 0;
  for (int i = static_cast<int>(precision.size()) - 2; i >= 0; --i) {
    precision[i] = std::max(precision[i], precision[i + 1]);
  }
  for (size_t i = 0; i < precision.size(); ++i) {
    ap += (recall[i] - prev_recall) * precision[i];
    prev_recall = recall[i];
  }
  return ap;
}

}  // namespace vabs::jobs
