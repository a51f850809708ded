// Builds a Town from a planner graph: lanes and connectors, junction areas, sidewalks, lane
// markings, traffic lights, the procedural dressing (buildings, fences, walls, poles, trees,
// signs) and the pedestrian walk network.
//
// Every junction is a square of half size J = lane width + sidewalk width around its node, cut
// in a 3 × 3 grid at ±lane width: the centre cell and the cells towards a road are paved, the
// others are sidewalk. Roads run between junction squares with a sidewalk on each side; the
// dressing stands behind the sidewalks' outer edge, so a car leaving the road meets it.
#include "sim/town.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include <nlohmann/json.hpp>

#include "shared/rng.h"
#include "sim/embedded_data.h"

namespace vabs::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

double AngleOf(Vec2 d) { return std::atan2(d.y, d.x); }

void FinishLane(Lane* lane) {
  lane->s_m.assign(lane->points.size(), 0.0);
  for (size_t i = 1; i < lane->points.size(); ++i)
    lane->s_m[i] = lane->s_m[i - 1] + (lane->points[i] - lane->points[i - 1]).Norm();
  lane->length_m = lane->s_m.back();
}

// A quad from a centre line a-b with lateral extent [lat0, lat1] (to the left of a→b).
std::array<Vec2, 4> StripQuad(Vec2 a, Vec2 b, double lat0, double lat1) {
  const Vec2 n = (b - a).Normalized().Left();
  return {a + n * lat0, b + n * lat0, b + n * lat1, a + n * lat1};
}

// An axis-free rectangle quad from a centre, direction and half extents (counter-clockwise).
std::array<Vec2, 4> RectQuad(Vec2 c, Vec2 u, double hl, double hw) {
  const Vec2 v = u.Left();
  return {c - u * hl - v * hw, c + u * hl - v * hw, c + u * hl + v * hw, c - u * hl + v * hw};
}

class TownBuilder {
 public:
  TownBuilder(Town* town, uint64_t seed) : t_(*town), rng_(seed) {}

  Status Build(const nlohmann::json& spec) {
    t_.unit_m = spec.value("unit_m", 8.215);
    std::map<std::pair<int, int>, int> node_index;
    for (const auto& n : spec.at("nodes")) {
      const int gx = n.at(0).get<int>(), gy = n.at(1).get<int>();
      node_index[{gx, gy}] = static_cast<int>(t_.nodes.size());
      RoadNode node;
      node.position = {gx * t_.unit_m, gy * t_.unit_m};
      t_.nodes.push_back(node);
    }
    for (const auto& e : spec.at("edges")) {
      const auto a = node_index.find({e.at("a").at(0).get<int>(), e.at("a").at(1).get<int>()});
      const auto b = node_index.find({e.at("b").at(0).get<int>(), e.at("b").at(1).get<int>()});
      if (a == node_index.end() || b == node_index.end())
        return Status::Corruption("towns.json: " + t_.name + ": an edge names a node not in \"nodes\"");
      RoadEdge edge;
      edge.a = a->second;
      edge.b = b->second;
      const Vec2 d = t_.nodes[edge.b].position - t_.nodes[edge.a].position;
      if (std::abs(d.x) > 1e-6 && std::abs(d.y) > 1e-6)
        return Status::Corruption("towns.json: " + t_.name + ": edge is not axis-aligned; the town builder needs grid roads");
      edge.length_m = d.Norm();
      if (edge.length_m < 2 * t_.junction_half_m + 10)
        return Status::Corruption("towns.json: " + t_.name + ": an edge is too short for two junctions");
      t_.nodes[edge.a].edges.push_back(static_cast<int>(t_.edges.size()));
      t_.nodes[edge.b].edges.push_back(static_cast<int>(t_.edges.size()));
      t_.edges.push_back(edge);
    }
    BuildJunctions();
    BuildRoadLanes();
    BuildConnectors();
    BuildLights();
    BuildGround();
    BuildDressing();
    BuildWalkNetwork();
    BuildBoundsAndGrid();
    return Status::Ok();
  }

 private:
  uint32_t NextId() { return next_id_++; }

  // Direction of edge e leaving node n.
  Vec2 EdgeDirFrom(int e, int n) const {
    const RoadEdge& edge = t_.edges[e];
    const int other = edge.a == n ? edge.b : edge.a;
    return (t_.nodes[other].position - t_.nodes[n].position).Normalized();
  }
  // Whether node n has a road leaving in direction d (axis-aligned unit vector).
  bool HasArm(int n, Vec2 d) const {
    for (int e : t_.nodes[n].edges)
      if (EdgeDirFrom(e, n).Dot(d) > 0.9) return true;
    return false;
  }

  void BuildJunctions() {
    for (size_t n = 0; n < t_.nodes.size(); ++n) {
      Junction j;
      j.id = static_cast<int>(t_.junctions.size());
      j.node = static_cast<int>(n);
      j.center = t_.nodes[n].position;
      j.half_size_m = t_.junction_half_m;
      j.signalized = t_.nodes[n].edges.size() >= 3;
      t_.nodes[n].junction = j.id;
      t_.junctions.push_back(j);
    }
  }

  void BuildRoadLanes() {
    const double J = t_.junction_half_m;
    for (size_t e = 0; e < t_.edges.size(); ++e) {
      RoadEdge& edge = t_.edges[e];
      for (int dir = 0; dir < 2; ++dir) {
        const int from = dir == 0 ? edge.a : edge.b, to = dir == 0 ? edge.b : edge.a;
        const Vec2 pa = t_.nodes[from].position, pb = t_.nodes[to].position;
        const Vec2 d = (pb - pa).Normalized();
        const Vec2 off = d.Right() * (t_.lane_width_m / 2);
        Lane lane;
        lane.id = static_cast<int>(t_.lanes.size());
        lane.kind = LaneKind::kRoad;
        lane.edge = static_cast<int>(e);
        lane.from_node = from;
        lane.to_node = to;
        lane.points = {pa + d * J + off, pb - d * J + off};
        lane.instance_id = NextId();
        FinishLane(&lane);
        (dir == 0 ? edge.lane_ab : edge.lane_ba) = lane.id;
        t_.junctions[t_.nodes[to].junction].incoming_lanes.push_back(lane.id);
        t_.junctions[t_.nodes[from].junction].outgoing_lanes.push_back(lane.id);
        t_.lanes.push_back(lane);
      }
    }
  }

  void BuildConnectors() {
    for (Junction& j : t_.junctions) {
      const bool dead_end = t_.nodes[j.node].edges.size() == 1;
      for (int in : j.incoming_lanes) {
        for (int out : j.outgoing_lanes) {
          if (t_.lanes[in].edge == t_.lanes[out].edge && !dead_end) continue;  // no U-turns
          const Vec2 p0 = t_.lanes[in].points.back(), p1 = t_.lanes[out].points.front();
          const Vec2 din = (t_.lanes[in].points.back() - t_.lanes[in].points.front()).Normalized();
          const Vec2 dout = (t_.lanes[out].points.back() - t_.lanes[out].points.front()).Normalized();
          Lane c;
          c.id = static_cast<int>(t_.lanes.size());
          c.kind = LaneKind::kJunction;
          c.junction = j.id;
          c.from_node = c.to_node = j.node;
          const double cross = din.Cross(dout);
          c.turn = cross > 0.5 ? Turn::kLeft : cross < -0.5 ? Turn::kRight : Turn::kStraight;
          if (c.turn == Turn::kStraight && din.Dot(dout) > 0) {
            c.points = {p0, p1};
          } else if (c.turn == Turn::kStraight) {
            // U-turn at a dead end: a half circle.
            const Vec2 mid = (p0 + p1) * 0.5;
            const double r = (p1 - p0).Norm() / 2;
            for (int k = 0; k <= 12; ++k) {
              const double a = AngleOf(p0 - mid) + (kPi * k / 12);
              c.points.push_back(mid + FromYaw(a) * r);
            }
          } else {
            // Quadratic Bézier with the control point where the two lane lines meet.
            const double tt = (p1 - p0).Cross(dout) / din.Cross(dout);
            const Vec2 ctrl = p0 + din * tt;
            constexpr int kSegments = 12;
            for (int k = 0; k <= kSegments; ++k) {
              const double u = double(k) / kSegments;
              c.points.push_back(p0 * ((1 - u) * (1 - u)) + ctrl * (2 * u * (1 - u)) + p1 * (u * u));
            }
          }
          c.instance_id = NextId();
          FinishLane(&c);
          c.prev = {in};
          c.next = {out};
          t_.lanes[in].next.push_back(c.id);
          t_.lanes[out].prev.push_back(c.id);
          j.connectors.push_back(c.id);
          t_.lanes.push_back(c);
        }
      }
    }
  }

  void BuildLights() {
    const double lw = t_.lane_width_m;
    for (Junction& j : t_.junctions) {
      if (!j.signalized) continue;
      for (int in : j.incoming_lanes) {
        const Lane& lane = t_.lanes[in];
        const Vec2 d = (lane.points.back() - lane.points.front()).Normalized();
        TrafficLightHead h;
        h.id = static_cast<int>(t_.light_heads.size());
        h.instance_id = NextId();
        h.junction = j.id;
        h.approach_lane = in;
        h.stop_point = lane.points.back();
        h.stop_yaw_rad = AngleOf(d);
        // On the far-side corner to the left of the approach, by the kerb (clear of the
        // walkway), facing the stop line: from the stop position the head (3.2 m up) is ~15 m
        // ahead and 20° left, inside the camera's view (a head on the near side, above the car,
        // is not). On the far-left corner the other approaches' heads are seen from behind, or
        // edge-on at more than 70° (on the far-right one a crossing approach's lamps face the
        // camera at 45°, bigger than the own light).
        h.pole_position = j.center + d * (j.half_size_m - 0.5) + d.Left() * (lw + 0.5);
        h.head_height_m = 3.2;
        h.facing_yaw_rad = WrapAngle(AngleOf(d) + kPi);
        t_.lanes[in].light_head = h.id;
        j.light_heads.push_back(h.id);
        t_.light_heads.push_back(h);
        // The pole and the lamp box as static objects (the lamp's class follows its state).
        StaticObject pole;
        pole.class_id = ClassId::kPole;
        pole.instance_id = NextId();
        pole.shape = Shape::kCylinder;
        pole.box = {h.pole_position, 0, 0.12, 0.12};
        pole.height_m = h.head_height_m + 0.6;
        t_.objects.push_back(pole);
        StaticObject lamp;
        lamp.class_id = ClassId::kRedLight;
        lamp.instance_id = h.instance_id;
        lamp.box = {h.pole_position - d * 0.25, h.facing_yaw_rad, h.head_half_size_m[0], h.head_half_size_m[1]};
        lamp.z_min_m = h.head_height_m - h.head_half_size_m[2];
        lamp.height_m = 2 * h.head_half_size_m[2];
        lamp.collidable = false;
        lamp.light_head = h.id;
        t_.objects.push_back(lamp);
      }
    }
  }

  void AddGround(ClassId cls, const std::array<Vec2, 4>& q, double z, uint16_t style = 0) {
    GroundQuad g;
    g.class_id = cls;
    g.instance_id = NextId();
    g.style_id = style;
    g.corners = q;
    g.z_m = z;
    t_.ground.push_back(g);
  }

  void BuildGround() {
    const double lw = t_.lane_width_m, J = t_.junction_half_m;
    const double zs = kCurbHeightM;
    const uint16_t style = static_cast<uint16_t>(t_.style);
    for (const RoadEdge& edge : t_.edges) {
      const Vec2 pa = t_.nodes[edge.a].position, pb = t_.nodes[edge.b].position;
      const Vec2 d = (pb - pa).Normalized();
      const Vec2 a = pa + d * J, b = pb - d * J;
      AddGround(ClassId::kRoad, StripQuad(a, b, -lw, lw), 0, style);
      AddGround(ClassId::kSidewalk, StripQuad(a, b, lw, J), zs, style);
      AddGround(ClassId::kSidewalk, StripQuad(a, b, -J, -lw), zs, style);
      // Markings: a dashed centre line (3 m on, 3 m off) and solid edge lines.
      const double len = (b - a).Norm();
      for (double s = 1.5; s + 3 <= len; s += 6)
        AddGround(ClassId::kLaneMarking, StripQuad(a + d * s, a + d * (s + 3), -0.075, 0.075), 0.01);
      AddGround(ClassId::kLaneMarking, StripQuad(a, b, lw - 0.35, lw - 0.2), 0.01);
      AddGround(ClassId::kLaneMarking, StripQuad(a, b, -lw + 0.2, -lw + 0.35), 0.01);
    }
    for (const Junction& j : t_.junctions) {
      const Vec2 c = j.center;
      // The 3 × 3 cells: centre and arms paved, the rest sidewalk.
      const double cuts[4] = {-J, -lw, lw, J};
      for (int ix = 0; ix < 3; ++ix)
        for (int iy = 0; iy < 3; ++iy) {
          const double x0 = cuts[ix], x1 = cuts[ix + 1], y0 = cuts[iy], y1 = cuts[iy + 1];
          bool paved = ix == 1 && iy == 1;
          if (ix == 1 && iy != 1) paved = HasArm(j.node, {0, iy == 2 ? 1.0 : -1.0});
          if (iy == 1 && ix != 1) paved = HasArm(j.node, {ix == 2 ? 1.0 : -1.0, 0});
          const std::array<Vec2, 4> q = {c + Vec2{x0, y0}, c + Vec2{x1, y0}, c + Vec2{x1, y1}, c + Vec2{x0, y1}};
          AddGround(paved ? ClassId::kRoad : ClassId::kSidewalk, q, paved ? 0 : zs, style);
        }
      // Stop lines and zebra crossings on the arms of signalised junctions.
      if (!j.signalized) continue;
      for (int in : j.incoming_lanes) {
        const Lane& lane = t_.lanes[in];
        const Vec2 d = (lane.points.back() - lane.points.front()).Normalized();
        const Vec2 end = lane.points.back();
        AddGround(ClassId::kLaneMarking, RectQuad(end - d * 0.25, d, 0.2, lw / 2 - 0.1), 0.01);
      }
      for (int e : t_.nodes[j.node].edges) {
        const Vec2 d = EdgeDirFrom(e, j.node);
        const Vec2 mid = c + d * ((lw + J) / 2);
        for (double lat = -lw + 0.5; lat <= lw - 0.5; lat += 1.0)
          AddGround(ClassId::kLaneMarking, RectQuad(mid + d.Left() * lat, d, (J - lw) / 2 - 0.4, 0.25), 0.01);
      }
    }
  }

  StaticObject MakeBox(ClassId cls, Vec2 center, double yaw, double hl, double hw, double h,
                       uint16_t style, double z0 = 0, bool collidable = true) {
    StaticObject o;
    o.class_id = cls;
    o.instance_id = NextId();
    o.style_id = style;
    o.box = {center, yaw, hl, hw};
    o.z_min_m = z0;
    o.height_m = h;
    o.collidable = collidable;
    return o;
  }

  void AddTree(Vec2 p, double scale) {
    StaticObject trunk = MakeBox(ClassId::kVegetation, p, 0, 0.25, 0.25, 2.5 * scale, 0);
    trunk.shape = Shape::kCylinder;
    t_.objects.push_back(trunk);
    StaticObject crown = MakeBox(ClassId::kVegetation, p, 0, 1.8 * scale, 1.8 * scale, 3.0 * scale,
                                 static_cast<uint16_t>(1 + rng_.Below(3)), 2.0 * scale, false);
    crown.shape = Shape::kCylinder;
    t_.objects.push_back(crown);
  }

  // The frontage behind one sidewalk: from `a` to `b` along the barrier line, objects extend to
  // the left of a→b (away from the road) by up to max_depth.
  void DressFrontage(Vec2 a, Vec2 b, double max_depth, bool corners_clear) {
    const Vec2 d = (b - a).Normalized(), n = d.Left();
    const double yaw = AngleOf(d);
    const double len = (b - a).Norm();
    const bool town1 = t_.style == 0;
    const double clear = corners_clear ? std::min(max_depth + 1, len / 2) : 0;
    // Thin fences or walls where a corner neighbour's frontage may stand.
    auto thin = [&](double s0, double s1) {
      if (s1 - s0 < 0.1) return;
      const Vec2 c = a + d * ((s0 + s1) / 2);
      if (town1)
        t_.objects.push_back(MakeBox(ClassId::kFence, c + n * 0.05, yaw, (s1 - s0) / 2, 0.05, 1.4, 0));
      else
        t_.objects.push_back(MakeBox(ClassId::kWall, c + n * 0.2, yaw, (s1 - s0) / 2, 0.2, 2.2, 1));
    };
    thin(0, clear);
    thin(len - clear, len);
    double s = clear;
    while (s < len - clear - 0.5) {
      const double lot = std::min(rng_.Uniform(8, 20), len - clear - s);
      const Vec2 c = a + d * (s + lot / 2);
      const double u = rng_.Uniform();
      // Town01: low houses, fences with trees behind, hedges. Town02: taller blocks and walls.
      const double p_building = town1 ? 0.5 : 0.75;
      const double p_fence = town1 ? 0.3 : 0.05;
      if (u < p_building) {
        const double depth = rng_.Uniform(6, std::max(6.5, max_depth));
        const double height = town1 ? rng_.Uniform(5, 11) : rng_.Uniform(8, 24);
        const uint16_t style = static_cast<uint16_t>((town1 ? 0 : 8) + rng_.Below(8));
        t_.objects.push_back(MakeBox(ClassId::kBuilding, c + n * (depth / 2), yaw, lot / 2 - 0.05,
                                     depth / 2, height, style));
      } else if (u < p_building + p_fence) {
        t_.objects.push_back(MakeBox(ClassId::kFence, c + n * 0.05, yaw, lot / 2, 0.05, 1.4,
                                     static_cast<uint16_t>(rng_.Below(3))));
        for (double k = 2; k < lot - 1; k += rng_.Uniform(4, 7)) AddTree(a + d * (s + k) + n * 2.5, rng_.Uniform(0.8, 1.3));
      } else if (u < p_building + p_fence + 0.1 || !town1) {
        t_.objects.push_back(MakeBox(ClassId::kWall, c + n * 0.2, yaw, lot / 2, 0.2, rng_.Uniform(1.8, 3.0),
                                     static_cast<uint16_t>(rng_.Below(3))));
        if (!town1) for (double k = 3; k < lot - 2; k += 6) AddTree(a + d * (s + k) + n * 3.0, 1.0);
      } else {
        t_.objects.push_back(MakeBox(ClassId::kVegetation, c + n * 0.6, yaw, lot / 2, 0.6, 1.3, 4));
      }
      s += lot;
    }
  }

  void BuildDressing() {
    const double lw = t_.lane_width_m, J = t_.junction_half_m;
    // Depth room behind a frontage: half the distance to the nearest parallel road, less
    // that road's half-width-with-sidewalk, capped.
    auto room = [&](Vec2 p, Vec2 n) {
      double best = 14.0;
      for (const RoadEdge& e : t_.edges) {
        const Vec2 a = t_.nodes[e.a].position, b = t_.nodes[e.b].position;
        const Vec2 d = (b - a).Normalized();
        if (std::abs(d.Dot(n)) > 0.1) continue;  // not parallel
        const double dist = (a - p).Dot(n);      // ahead along n
        const double along0 = (p - a).Dot(d), len = (b - a).Norm();
        if (dist <= 0.5 || along0 < -J || along0 > len + J) continue;
        best = std::min(best, (dist - J) / 2 - 0.5);
      }
      return std::max(best, 1.0);
    };
    for (const RoadEdge& edge : t_.edges) {
      const Vec2 pa = t_.nodes[edge.a].position, pb = t_.nodes[edge.b].position;
      const Vec2 d = (pb - pa).Normalized();
      const Vec2 a = pa + d * J, b = pb - d * J;
      for (int side = 0; side < 2; ++side) {
        const Vec2 n = side == 0 ? d.Left() : d.Right();
        const Vec2 fa = a + n * J, fb = b + n * J;
        const Vec2 mid = (fa + fb) * 0.5;
        if (side == 0) DressFrontage(fa, fb, room(mid, n), true);  // left of fa→fb is +n
        else DressFrontage(fb, fa, room(mid, n), true);
        // Street furniture on the sidewalk: lamps near the curb, trees in Town01, a sign.
        const double len = (b - a).Norm();
        for (double s = rng_.Uniform(4, 12); s < len - 3; s += rng_.Uniform(22, 34)) {
          StaticObject lamp = MakeBox(ClassId::kPole, a + d * s + n * (lw + 0.5), 0, 0.1, 0.1, 5.5, 0);
          lamp.shape = Shape::kCylinder;
          t_.objects.push_back(lamp);
        }
        if (t_.style == 0)
          for (double s = rng_.Uniform(8, 16); s < len - 5; s += rng_.Uniform(15, 25))
            AddTree(a + d * s + n * (J - 0.6), rng_.Uniform(0.8, 1.1));
        if (rng_.Bernoulli(0.5)) {
          // A sign at the start of the lane on this side (lanes keep right: side 1 drives a→b).
          const Vec2 p = (side == 1 ? a + d * 3.0 : b - d * 3.0) + n * (lw + 0.4);
          StaticObject post = MakeBox(ClassId::kPole, p, 0, 0.05, 0.05, 2.0, 1);
          post.shape = Shape::kCylinder;
          t_.objects.push_back(post);
          const double facing = AngleOf(side == 1 ? d * -1.0 : d);
          t_.objects.push_back(MakeBox(ClassId::kTrafficSign, p, facing, 0.03, 0.35, 0.7,
                                       static_cast<uint16_t>(rng_.Below(4)), 2.0, false));
        }
      }
    }
    // Closed sides of junctions: a frontage across the side, a metre longer each way so that
    // the outer corners have no gap.
    for (const Junction& j : t_.junctions) {
      const Vec2 dirs[4] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
      for (const Vec2& n : dirs) {
        if (HasArm(j.node, n)) continue;
        const Vec2 base = j.center + n * J;
        const Vec2 t = n.Right();  // so that left of t is +n
        DressFrontage(base - t * (J + 1), base + t * (J + 1), room(base, n), false);
      }
    }
  }

  void BuildWalkNetwork() {
    const double off = t_.junction_half_m - t_.sidewalk_width_m / 2;
    // Four corner nodes per junction: index 4 * junction + quadrant (++, −+, −−, +−).
    auto quadrant = [](Vec2 v) { return v.x > 0 ? (v.y > 0 ? 0 : 3) : (v.y > 0 ? 1 : 2); };
    for (const Junction& j : t_.junctions) {
      const Vec2 corners[4] = {{off, off}, {-off, off}, {-off, -off}, {off, -off}};
      for (const Vec2& c : corners) t_.walk_nodes.push_back({j.center + c, {}});
    }
    auto link = [&](int a, int b, bool crossing, int edge) {
      WalkLink l;
      l.a = a;
      l.b = b;
      l.crossing = crossing;
      l.edge = edge;
      l.length_m = (t_.walk_nodes[b].position - t_.walk_nodes[a].position).Norm();
      const int id = static_cast<int>(t_.walk_links.size());
      t_.walk_nodes[a].links.push_back(id);
      t_.walk_nodes[b].links.push_back(id);
      t_.walk_links.push_back(l);
      return id;
    };
    t_.edge_walk_links.assign(t_.edges.size(), {-1, -1});
    for (size_t e = 0; e < t_.edges.size(); ++e) {
      const RoadEdge& edge = t_.edges[e];
      const Vec2 d = (t_.nodes[edge.b].position - t_.nodes[edge.a].position).Normalized();
      for (int side = 0; side < 2; ++side) {
        const Vec2 n = side == 0 ? d.Left() : d.Right();
        const int ja = t_.nodes[edge.a].junction, jb = t_.nodes[edge.b].junction;
        const int qa = quadrant(d + n), qb = quadrant(d * -1.0 + n);
        t_.edge_walk_links[e][side] = link(4 * ja + qa, 4 * jb + qb, false, static_cast<int>(e));
      }
    }
    for (const Junction& j : t_.junctions) {
      const Vec2 dirs[4] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
      for (const Vec2& n : dirs) {
        // The two corners on this side; a zebra across an arm, a sidewalk along a closed side.
        const int q0 = quadrant(n + n.Left()), q1 = quadrant(n + n.Right());
        link(4 * j.id + q0, 4 * j.id + q1, HasArm(j.node, n), -1);
      }
    }
  }

  void BuildBoundsAndGrid() {
    Vec2 lo{std::numeric_limits<double>::max(), std::numeric_limits<double>::max()};
    Vec2 hi{-lo.x, -lo.y};
    auto grow = [&](Vec2 p, double r) {
      lo = {std::min(lo.x, p.x - r), std::min(lo.y, p.y - r)};
      hi = {std::max(hi.x, p.x + r), std::max(hi.y, p.y + r)};
    };
    for (const StaticObject& o : t_.objects) grow(o.box.center, std::hypot(o.box.half_length_m, o.box.half_width_m));
    for (const GroundQuad& g : t_.ground)
      for (const Vec2& c : g.corners) grow(c, 0);
    t_.min_corner = lo;
    t_.max_corner = hi;
    StaticGrid& g = t_.grid;
    g.cell_m = 8.0;
    g.origin = lo - Vec2{1, 1};
    g.nx = static_cast<int>((hi.x - g.origin.x) / g.cell_m) + 2;
    g.ny = static_cast<int>((hi.y - g.origin.y) / g.cell_m) + 2;
    std::vector<std::vector<int>> cells(static_cast<size_t>(g.nx) * g.ny);
    for (size_t i = 0; i < t_.objects.size(); ++i) {
      const StaticObject& o = t_.objects[i];
      if (!o.collidable) continue;
      const double r = std::hypot(o.box.half_length_m, o.box.half_width_m);
      for (int cy = t_.CellY(o.box.center.y - r); cy <= t_.CellY(o.box.center.y + r); ++cy)
        for (int cx = t_.CellX(o.box.center.x - r); cx <= t_.CellX(o.box.center.x + r); ++cx)
          cells[cy * g.nx + cx].push_back(static_cast<int>(i));
    }
    g.cell_begin.assign(cells.size() + 1, 0);
    for (size_t c = 0; c < cells.size(); ++c) {
      g.cell_begin[c + 1] = g.cell_begin[c] + static_cast<int>(cells[c].size());
      g.items.insert(g.items.end(), cells[c].begin(), cells[c].end());
    }
  }

  Town& t_;
  Rng rng_;
  uint32_t next_id_ = 1;
};

}  // namespace

Pose Lane::At(double s) const {
  s = std::clamp(s, 0.0, length_m);
  const auto it = std::upper_bound(s_m.begin(), s_m.end(), s);
  size_t i = it == s_m.begin() ? 0 : static_cast<size_t>(it - s_m.begin()) - 1;
  if (i + 1 >= points.size()) i = points.size() - 2;
  const double seg = s_m[i + 1] - s_m[i];
  const double u = seg > 0 ? (s - s_m[i]) / seg : 0;
  const Vec2 d = points[i + 1] - points[i];
  return {points[i] + d * u, std::atan2(d.y, d.x)};
}

double Lane::Project(Vec2 p, double* lateral_m) const {
  double best = std::numeric_limits<double>::max(), best_s = 0, best_lat = 0;
  for (size_t i = 0; i + 1 < points.size(); ++i) {
    const Vec2 d = points[i + 1] - points[i];
    const double len2 = d.SquaredNorm();
    const double u = len2 > 0 ? std::clamp((p - points[i]).Dot(d) / len2, 0.0, 1.0) : 0;
    const Vec2 q = points[i] + d * u;
    const double dist2 = (p - q).SquaredNorm();
    if (dist2 < best) {
      best = dist2;
      best_s = s_m[i] + u * std::sqrt(len2);
      best_lat = d.Normalized().Cross(p - points[i]);
    }
  }
  if (lateral_m) *lateral_m = best_lat;
  return best_s;
}

int Town::CellX(double x) const {
  return std::clamp(static_cast<int>((x - grid.origin.x) / grid.cell_m), 0, grid.nx - 1);
}
int Town::CellY(double y) const {
  return std::clamp(static_cast<int>((y - grid.origin.y) / grid.cell_m), 0, grid.ny - 1);
}

int Town::NearestRoadLane(Vec2 p, double yaw_rad, double max_dist_m, double* s_m) const {
  int best = -1;
  double best_dist = max_dist_m;
  const Vec2 h = FromYaw(yaw_rad);
  for (const Lane& lane : lanes) {
    if (lane.kind != LaneKind::kRoad) continue;
    const Vec2 d = (lane.points.back() - lane.points.front()).Normalized();
    if (d.Dot(h) < 0) continue;
    double lat = 0;
    const double s = lane.Project(p, &lat);
    const double along_out = std::max({0.0, -(p - lane.points.front()).Dot(d), (p - lane.points.back()).Dot(d)});
    const double dist = std::hypot(lat, along_out);
    if (dist < best_dist) {
      best_dist = dist;
      best = lane.id;
      if (s_m) *s_m = s;
    }
  }
  return best;
}

bool Town::OnRoad(Vec2 p) const {
  for (const RoadEdge& e : edges) {
    const Vec2 a = nodes[e.a].position, b = nodes[e.b].position;
    const Vec2 d = (b - a).Normalized();
    const double along = (p - a).Dot(d), lat = d.Cross(p - a);
    if (along >= 0 && along <= e.length_m && std::abs(lat) <= lane_width_m) return true;
  }
  for (const Junction& j : junctions) {
    const Vec2 r = p - j.center;
    if (std::abs(r.x) <= lane_width_m && std::abs(r.y) <= lane_width_m) return true;
  }
  return false;
}

std::vector<std::string> TownNames() { return {"Town01", "Town02"}; }

Result<std::shared_ptr<const Town>> LoadTown(std::string_view name) {
  nlohmann::json all;
  try {
    all = nlohmann::json::parse(internal::EmbeddedTownsJson());
  } catch (const std::exception& e) {
    return Status::Corruption(std::string("embedded towns.json does not parse: ") + e.what());
  }
  for (const auto& spec : all.at("towns")) {
    if (spec.value("name", "") != name) continue;
    auto town = std::make_shared<Town>();
    town->name = std::string(name);
    town->style = name == "Town01" ? 0 : 1;
    TownBuilder builder(town.get(), HashName(name));
    try {
      VABS_RETURN_IF_ERROR(builder.Build(spec));
    } catch (const std::exception& e) {
      return Status::Corruption("towns.json: " + town->name + ": " + e.what());
    }
    return std::shared_ptr<const Town>(std::move(town));
  }
  return Status::NotFound("no town named \"" + std::string(name) + "\"; the towns are Town01 and Town02");
}

}  // namespace vabs::sim
