// Coarse polygons from ground-truth masks: findContours → approxPolyDP → fill, per class.
#include "jobs/dataset/coarse_labels.h"

#include <algorithm>
#include <opencv2/imgproc.hpp>

#include "jobs/dataset/annotation.h"
#include "shared/status.h"

namespace vabs::jobs {
namespace {

// Nesting depth of contour i in a RETR_TREE hierarchy: 0 outer boundary, 1 hole, 2 island in a
// hole, ...
int Depth(const std::vector<cv::Vec4i>& hierarchy, int i) {
  int depth = 0;
  for (int p = hierarchy[i][3]; p >= 0; p = hierarchy[p][3]) ++depth;
  return depth;
}

}  // namespace

std::vector<uint8_t> CoarseMask(const uint8_t* labels, int w, int h,
                                const std::vector<uint8_t>& class_ids, int error_px,
                                int* vertices_out) {
  VABS_CHECK(labels != nullptr && w > 0 && h > 0 && error_px >= 0 && class_ids.size() < 255);
  const cv::Mat truth(h, w, CV_8UC1, const_cast<uint8_t*>(labels));
  std::vector<uint8_t> out(static_cast<size_t>(w) * h, kOutsideClassSet);
  cv::Mat coarse_all(h, w, CV_8UC1, out.data());
  int vertices = 0;
  cv::Mat mask, padded, filled;
  std::vector<std::vector<cv::Point>> contours;
  std::vector<cv::Vec4i> hierarchy;
  for (size_t k = 0; k < class_ids.size(); ++k) {
    cv::compare(truth, cv::Scalar(class_ids[k]), mask, cv::CMP_EQ);  // 255 where the class is
    if (error_px == 0) {
      // The exact polygons (CHAIN_APPROX_SIMPLE keeps the corners) are the mask itself.
      cv::findContours(mask, contours, hierarchy, cv::RETR_TREE, cv::CHAIN_APPROX_SIMPLE);
      for (const auto& c : contours) vertices += static_cast<int>(c.size());
      coarse_all.setTo(cv::Scalar(static_cast<int>(k)), mask);
      continue;
    }
    // Pad the mask by replicating its edge: a region that leaves the frame gets its polygon
    // corners outside the image (as an annotator clicks them), so the image border is not a
    // boundary to simplify against.
    const int pad = error_px + 1;
    cv::copyMakeBorder(mask, padded, pad, pad, pad, pad, cv::BORDER_REPLICATE);
    cv::findContours(padded, contours, hierarchy, cv::RETR_TREE, cv::CHAIN_APPROX_NONE);
    // Draw outer boundaries, then holes, then islands in holes, ... so nesting survives.
    std::vector<int> order(contours.size()), depth(contours.size());
    for (size_t i = 0; i < contours.size(); ++i) {
      order[i] = static_cast<int>(i);
      depth[i] = Depth(hierarchy, static_cast<int>(i));
    }
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return depth[a] < depth[b]; });
    filled = cv::Mat::zeros(padded.size(), CV_8UC1);
    std::vector<std::vector<cv::Point>> polygon(1);
    for (int i : order) {
      double epsilon = error_px;
      if (depth[i] % 2 == 0) {
        // A region narrower than twice the bound (a lane-marking dash, a far strip of road)
        // would collapse to a line of no area; an annotator still clicks a polygon around it,
        // off by at most half its width.
        const double perimeter = cv::arcLength(contours[i], /*closed=*/true);
        const double pixels = cv::contourArea(contours[i]) + perimeter / 2;  // pixel centres
        if (perimeter > 0) epsilon = std::min(epsilon, std::max(1.0, pixels / perimeter));
      }
      cv::approxPolyDP(contours[i], polygon[0], epsilon, /*closed=*/true);
      vertices += static_cast<int>(polygon[0].size());
      if (depth[i] % 2 == 0) {
        cv::fillPoly(filled, polygon, cv::Scalar(255));
      } else {
        // A hole's contour runs over the class's own pixels around it: clear the inside, then
        // give its edge back. A hole thinner than the bound closes.
        cv::fillPoly(filled, polygon, cv::Scalar(0));
        cv::polylines(filled, polygon, /*isClosed=*/true, cv::Scalar(255));
      }
    }
    coarse_all.setTo(cv::Scalar(static_cast<int>(k)), filled(cv::Rect(pad, pad, w, h)));
  }
  if (vertices_out != nullptr) *vertices_out = vertices;
  return out;
}

}  // namespace vabs::jobs
