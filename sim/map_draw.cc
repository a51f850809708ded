// Top-down town map with OpenCV drawing: y north is up in the image.
#include "sim/map_draw.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace vabs::sim {
namespace {

cv::Scalar ClassColour(ClassId c) {
  switch (c) {  // BGR, after CARLA's label palette
    case ClassId::kRoad: return {128, 64, 128};
    case ClassId::kLaneMarking: return {50, 234, 157};
    case ClassId::kSidewalk: return {232, 35, 244};
    case ClassId::kBuilding: return {70, 70, 70};
    case ClassId::kFence: return {153, 153, 190};
    case ClassId::kPole: return {153, 153, 153};
    case ClassId::kVegetation: return {35, 142, 107};
    case ClassId::kWall: return {156, 102, 102};
    case ClassId::kTrafficSign: return {0, 220, 220};
    case ClassId::kGreenLight: return {0, 200, 0};
    case ClassId::kRedLight: return {0, 0, 230};
    default: return {40, 40, 40};
  }
}

cv::Scalar RouteColour(int id) {
  return cv::Scalar(255, 200 - (id * 7) % 150, 50 + (id * 37) % 200);
}

// The map with a legend panel on its right: what each mark means and each route's colour.
cv::Mat WithLegend(const cv::Mat& map, const std::vector<Route>& routes) {
  constexpr int kWidth = 210, kRow = 16;
  const int rows = 9 + static_cast<int>(routes.size());
  cv::Mat panel(std::max(map.rows, 12 + rows * kRow), kWidth, CV_8UC3, cv::Scalar(30, 30, 30));
  int y = 14;
  auto text = [&](const std::string& t, int x) {
    cv::putText(panel, t, {x, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {230, 230, 230}, 1,
                cv::LINE_AA);
    y += kRow;
  };
  auto dot = [&](cv::Scalar c, const std::string& t) {
    cv::circle(panel, {14, y}, 4, c, cv::FILLED);
    text(t, 26);
  };
  auto swatch = [&](cv::Scalar c, const std::string& t) {
    cv::rectangle(panel, {8, y - 4}, {20, y + 4}, c, cv::FILLED);
    text(t, 26);
  };
  text("legend", 8);
  dot({0, 255, 0}, "route start (number = route)");
  dot({0, 0, 255}, "route goal");
  swatch({0, 220, 0}, "light green (stop line, pole)");
  swatch({0, 220, 255}, "light yellow");
  swatch({0, 0, 230}, "light red");
  swatch({255, 255, 255}, "vehicle");
  dot({0, 140, 255}, "pedestrian");
  swatch({0, 255, 255}, "ego (on --route)");
  for (const Route& r : routes) {
    cv::line(panel, {8, y}, {20, y}, RouteColour(r.id), 2, cv::LINE_AA);
    text("route " + std::to_string(r.id), 26);
  }
  cv::Mat tall = map;
  if (map.rows < panel.rows) {
    cv::copyMakeBorder(map, tall, 0, panel.rows - map.rows, 0, 0, cv::BORDER_CONSTANT,
                       cv::Scalar(30, 30, 30));
  }
  cv::Mat out;
  cv::hconcat(tall, panel, out);
  return out;
}

}  // namespace

Status DrawMap(const Town& town, const std::vector<Route>& routes, const World* world,
               const std::string& path, double px_per_m) {
  const Vec2 lo = town.min_corner - Vec2{5, 5}, hi = town.max_corner + Vec2{5, 5};
  const int w = static_cast<int>((hi.x - lo.x) * px_per_m), h = static_cast<int>((hi.y - lo.y) * px_per_m);
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(60, 90, 60));
  auto px = [&](Vec2 p) {
    return cv::Point(static_cast<int>((p.x - lo.x) * px_per_m), static_cast<int>((hi.y - p.y) * px_per_m));
  };
  auto poly = [&](const Vec2* pts, int n, cv::Scalar colour) {
    std::vector<cv::Point> q;
    for (int i = 0; i < n; ++i) q.push_back(px(pts[i]));
    cv::fillConvexPoly(img, q, colour, cv::LINE_AA);
  };
  auto box = [&](const Box2& b, cv::Scalar colour) {
    const Vec2 u = FromYaw(b.yaw_rad) * b.half_length_m, v = FromYaw(b.yaw_rad).Left() * b.half_width_m;
    const Vec2 c[4] = {b.center - u - v, b.center + u - v, b.center + u + v, b.center - u + v};
    poly(c, 4, colour);
  };
  for (const GroundQuad& g : town.ground) poly(g.corners.data(), 4, ClassColour(g.class_id));
  for (const StaticObject& o : town.objects) {
    if (o.light_head >= 0) continue;
    if (o.shape == Shape::kCylinder)
      cv::circle(img, px(o.box.center), std::max(1, static_cast<int>(o.box.half_width_m * px_per_m)),
                 ClassColour(o.class_id), cv::FILLED, cv::LINE_AA);
    else
      box(o.box, ClassColour(o.class_id));
  }
  // Routes: start (green) → goal (red) along the lane centre lines.
  for (const Route& r : routes) {
    auto plan = PlanRoute(town, r.start, r.goal);
    if (!plan.ok()) continue;
    const cv::Scalar colour = RouteColour(r.id);
    for (size_t i = 0; i < plan->lanes.size(); ++i) {
      const Lane& lane = town.lanes[plan->lanes[i]];
      const double s0 = i == 0 ? plan->start_s_m : 0, s1 = i + 1 == plan->lanes.size() ? plan->goal_s_m : lane.length_m;
      for (double s = s0; s < s1; s += 2.0)
        cv::line(img, px(lane.At(s).position), px(lane.At(std::min(s + 2.0, s1)).position), colour, 1, cv::LINE_AA);
    }
    const cv::Point start = px(town.lanes[r.start.lane].At(r.start.s_m).position);
    cv::circle(img, start, 3, {0, 255, 0}, cv::FILLED);
    cv::circle(img, px(town.lanes[r.goal.lane].At(r.goal.s_m).position), 3, {0, 0, 255}, cv::FILLED);
    // The route's number at its start, in its colour, so that routes can be told apart.
    cv::putText(img, std::to_string(r.id), start + cv::Point(4, -4), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                {0, 0, 0}, 3, cv::LINE_AA);
    cv::putText(img, std::to_string(r.id), start + cv::Point(4, -4), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                colour, 1, cv::LINE_AA);
  }
  for (const TrafficLightHead& head : town.light_heads) {
    cv::Scalar colour(0, 0, 230);
    if (world) {
      const TrafficLightState s = world->light_state(head.id);
      colour = s == TrafficLightState::kGreen ? cv::Scalar(0, 220, 0)
               : s == TrafficLightState::kYellow ? cv::Scalar(0, 220, 255) : cv::Scalar(0, 0, 230);
    }
    const Vec2 d = FromYaw(head.stop_yaw_rad).Left() * (town.lane_width_m / 2);
    cv::line(img, px(head.stop_point - d), px(head.stop_point + d), colour, 2);
    cv::circle(img, px(head.pole_position), 3, colour, cv::FILLED);
  }
  if (world) {
    for (const Vehicle& v : world->vehicles()) box({v.pose.position, v.pose.yaw_rad, v.length_m / 2, v.width_m / 2}, {255, 255, 255});
    for (const Pedestrian& p : world->pedestrians())
      cv::circle(img, px(p.pose.position), std::max(2, static_cast<int>(p.radius_m * px_per_m)), {0, 140, 255}, cv::FILLED);
    const Ego& e = world->ego();
    box({e.pose.position, e.pose.yaw_rad, e.length_m / 2, e.width_m / 2}, {0, 255, 255});
  }
  cv::putText(img, town.name, {10, 30}, cv::FONT_HERSHEY_SIMPLEX, 1.0, {255, 255, 255}, 2);
  img = WithLegend(img, routes);
  try {
    if (!cv::imwrite(path, img)) return Status::Unavailable("could not write the map to " + path + "; check the folder exists and the extension");
  } catch (const cv::Exception& e) {
    return Status::Unavailable("could not write the map to " + path + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace vabs::sim
