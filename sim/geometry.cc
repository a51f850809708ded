// Overlap tests for oriented rectangles and circles (separating axes).
#include "sim/geometry.h"

#include <algorithm>

namespace vabs::sim {
namespace {

// Half the extent of a box projected on a unit axis.
double ProjectedRadius(const Box2& b, Vec2 axis) {
  const Vec2 u = FromYaw(b.yaw_rad);
  return b.half_length_m * std::abs(u.Dot(axis)) + b.half_width_m * std::abs(u.Left().Dot(axis));
}

}  // namespace

bool BoxesOverlap(const Box2& a, const Box2& b) {
  const Vec2 d = b.center - a.center;
  const double reach = std::hypot(a.half_length_m, a.half_width_m) + std::hypot(b.half_length_m, b.half_width_m);
  if (d.SquaredNorm() > reach * reach) return false;  // cheap reject
  const Vec2 ua = FromYaw(a.yaw_rad), ub = FromYaw(b.yaw_rad);
  const Vec2 axes[4] = {ua, ua.Left(), ub, ub.Left()};
  for (const Vec2& axis : axes) {
    if (std::abs(d.Dot(axis)) > ProjectedRadius(a, axis) + ProjectedRadius(b, axis)) return false;
  }
  return true;
}

bool CircleOverlapsBox(Vec2 center, double radius, const Box2& box) {
  return CircleOverlapsBox(center, radius, box, FromYaw(box.yaw_rad));
}

bool CircleOverlapsBox(Vec2 center, double radius, const Box2& box, Vec2 u) {
  const Vec2 d = center - box.center;
  const double lx = std::clamp(d.Dot(u), -box.half_length_m, box.half_length_m);
  const double ly = std::clamp(d.Dot(u.Left()), -box.half_width_m, box.half_width_m);
  const Vec2 nearest = box.center + u * lx + u.Left() * ly;
  return (center - nearest).SquaredNorm() <= radius * radius;
}

bool PointInBox(Vec2 p, const Box2& box) {
  const Vec2 u = FromYaw(box.yaw_rad);
  const Vec2 d = p - box.center;
  return std::abs(d.Dot(u)) <= box.half_length_m && std::abs(d.Dot(u.Left())) <= box.half_width_m;
}

double SignedDistanceToBox(Vec2 p, const Box2& box) {
  const Vec2 u = FromYaw(box.yaw_rad);
  const Vec2 d = p - box.center;
  const double qx = std::abs(d.Dot(u)) - box.half_length_m, qy = std::abs(d.Dot(u.Left())) - box.half_width_m;
  const double ox = std::max(qx, 0.0), oy = std::max(qy, 0.0);
  return std::sqrt(ox * ox + oy * oy) + std::min(std::max(qx, qy), 0.0);
}

}  // namespace vabs::sim
