// Small 2-D geometry for the simulator: vectors, poses and oriented-box overlap tests.
// The world frame: x east, y north, z up, metres; yaw in radians counter-clockwise from +x.
#pragma once

#include <cmath>

namespace vabs::sim {

struct Vec2 {
  double x = 0.0;
  double y = 0.0;

  Vec2 operator+(Vec2 o) const { return {x + o.x, y + o.y}; }
  Vec2 operator-(Vec2 o) const { return {x - o.x, y - o.y}; }
  Vec2 operator*(double k) const { return {x * k, y * k}; }
  Vec2& operator+=(Vec2 o) { x += o.x; y += o.y; return *this; }
  double Dot(Vec2 o) const { return x * o.x + y * o.y; }
  double Cross(Vec2 o) const { return x * o.y - y * o.x; }
  double Norm() const { return std::sqrt(x * x + y * y); }
  double SquaredNorm() const { return x * x + y * y; }
  // The unit vector, or (0, 0) for a zero vector.
  Vec2 Normalized() const {
    const double n = Norm();
    return n > 0 ? Vec2{x / n, y / n} : Vec2{};
  }
  // Rotated +90° (to the left of the direction).
  Vec2 Left() const { return {-y, x}; }
  // Rotated −90° (to the right of the direction; traffic keeps right).
  Vec2 Right() const { return {y, -x}; }
};

inline Vec2 FromYaw(double yaw_rad) { return {std::cos(yaw_rad), std::sin(yaw_rad)}; }
// Wraps an angle to (−π, π].
inline double WrapAngle(double a) {
  constexpr double kPi = 3.14159265358979323846;
  while (a > kPi) a -= 2 * kPi;
  while (a <= -kPi) a += 2 * kPi;
  return a;
}

struct Pose {
  Vec2 position;
  double yaw_rad = 0.0;
};

// A rectangle of half extents (half_length along the yaw direction, half_width across).
struct Box2 {
  Vec2 center;
  double yaw_rad = 0.0;
  double half_length_m = 0.0;
  double half_width_m = 0.0;
};

// Separating-axis test of two oriented rectangles; touching counts as overlapping.
bool BoxesOverlap(const Box2& a, const Box2& b);
// Whether a circle overlaps an oriented rectangle.
bool CircleOverlapsBox(Vec2 center, double radius, const Box2& box);
// The same with the box's unit axis FromYaw(box.yaw_rad) given (saves the sin/cos in loops).
bool CircleOverlapsBox(Vec2 center, double radius, const Box2& box, Vec2 axis);
// Whether a point lies inside an oriented rectangle.
bool PointInBox(Vec2 p, const Box2& box);
// Distance from p to the rectangle's outline: positive outside, negative inside.
double SignedDistanceToBox(Vec2 p, const Box2& box);

}  // namespace vabs::sim
