// A town's static world: the road graph, the lane network, and every static object as geometry
// that the renderer draws and the collision checks use. Built procedurally from the CARLA 0.8.4
// planner graphs (sim/data/towns.json, embedded in the binary). Immutable once built, so many
// worlds (and threads) share one Town through a shared_ptr<const Town>.
//
// Frame: x east, y north, z up, metres; yaw counter-clockwise from +x. Traffic keeps right.
// Ground geometry is flat (z of a quad is its top surface: roads 0, sidewalks kCurbHeightM).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "shared/status.h"
#include "sim/classes.h"
#include "sim/geometry.h"

namespace vabs::sim {

inline constexpr double kCurbHeightM = 0.15;

// A node of the planner graph: a junction (degree 3+), a corner (degree 2) or a dead end.
struct RoadNode {
  Vec2 position;
  std::vector<int> edges;  // indices into Town::edges
  int junction = -1;       // index into Town::junctions (every node has one)
};

// A two-way road between two nodes, one lane each way.
struct RoadEdge {
  int a = 0, b = 0;     // node indices
  double length_m = 0;  // node to node
  int lane_ab = -1;     // the lane driving a → b (index into Town::lanes)
  int lane_ba = -1;     // the lane driving b → a
};

enum class LaneKind : uint8_t { kRoad, kJunction };
enum class Turn : uint8_t { kStraight = 0, kLeft = 1, kRight = 2 };

// A lane centre line as a polyline with cumulative arc length. Road lanes run between two
// junction areas; junction lanes ("connectors") join an incoming road lane to an outgoing one.
struct Lane {
  int id = 0;
  LaneKind kind = LaneKind::kRoad;
  Turn turn = Turn::kStraight;  // for junction lanes
  int edge = -1;                // road lanes: the RoadEdge; junction lanes: -1
  int junction = -1;            // junction lanes: the Junction they cross; road lanes: -1
  int from_node = -1, to_node = -1;  // road lanes: the edge's ends in driving direction
  std::vector<Vec2> points;          // at least 2
  std::vector<double> s_m;           // cumulative arc length at each point, s_m[0] = 0
  double length_m = 0;
  std::vector<int> next;  // lanes that continue this one (road → connectors → road)
  std::vector<int> prev;
  // Road lanes that end at a signalised junction: the light head that governs them (its stop
  // line is this lane's end). -1 otherwise (corners have no lights).
  int light_head = -1;
  uint32_t instance_id = 0;

  // The pose at arc length s (clamped to [0, length_m]).
  Pose At(double s) const;
  // The arc length of the point on the centre line nearest to p, and the signed lateral offset
  // (positive to the left). Linear in the number of points.
  double Project(Vec2 p, double* lateral_m = nullptr) const;
};

// The paved square where roads meet, around a graph node.
struct Junction {
  int id = 0;
  int node = -1;
  Vec2 center;
  double half_size_m = 0;
  bool signalized = false;           // T-junctions and crossroads; corners are not
  std::vector<int> incoming_lanes;   // road lanes ending here (the approaches)
  std::vector<int> outgoing_lanes;   // road lanes starting here
  std::vector<int> connectors;       // junction lanes inside
  std::vector<int> light_heads;      // one per approach when signalized, in approach order
};

// A traffic light: a pole with one head per junction approach. Its state lives in the World.
struct TrafficLightHead {
  int id = 0;
  uint32_t instance_id = 0;  // of the head (the lamp box)
  int junction = -1;
  int approach_lane = -1;    // the road lane it governs
  Vec2 stop_point;           // centre of the stop line (the approach lane's end)
  double stop_yaw_rad = 0;   // driving direction at the stop line
  Vec2 pole_position;        // on the sidewalk corner, to the right of the approach
  double head_height_m = 0;  // the lamp box: centre height
  double head_half_size_m[3] = {0.2, 0.2, 0.5};  // x (along facing), y, z half extents
  double facing_yaw_rad = 0;  // the lamp faces the approaching traffic
};

enum class Shape : uint8_t { kBox, kCylinder };

// A static object: a box (oriented rectangle extruded from z_min to z_min + height) or an
// upright cylinder of radius half_width_m. Traffic light poles, sign posts, street lamps are
// kPole; their heads/plates are separate objects of their own class.
struct StaticObject {
  ClassId class_id = ClassId::kOther;
  uint32_t instance_id = 0;
  uint16_t style_id = 0;  // what it looks like (building style, colour index, …)
  Shape shape = Shape::kBox;
  Box2 box;               // footprint
  double z_min_m = 0;
  double height_m = 0;
  bool collidable = true;  // false for things above the car (sign plates, canopies, light heads)
  int light_head = -1;     // for the lamp boxes of traffic lights: the TrafficLightHead
};

// A flat quad on the ground: road surfaces, junction areas, sidewalks, lane markings.
// corners are counter-clockwise; z_m is the top surface.
struct GroundQuad {
  ClassId class_id = ClassId::kRoad;
  uint32_t instance_id = 0;
  uint16_t style_id = 0;
  std::array<Vec2, 4> corners;
  double z_m = 0;
};

// The pedestrian network: points on sidewalks joined by walkable links. Crossing links run
// across a road at a junction (a zebra crossing); jaywalking is decided by the World.
struct WalkNode {
  Vec2 position;
  std::vector<int> links;  // indices into Town::walk_links
};
struct WalkLink {
  int a = 0, b = 0;
  bool crossing = false;
  double length_m = 0;
  int edge = -1;  // sidewalk links along a road: that RoadEdge (for jaywalking across it)
};

// Uniform grid over the static objects, for O(1) collision queries.
struct StaticGrid {
  Vec2 origin;
  double cell_m = 8.0;
  int nx = 0, ny = 0;
  std::vector<int> cell_begin;  // nx*ny + 1 offsets into items
  std::vector<int> items;       // collidable StaticObject indices
};

struct Town {
  std::string name;        // "Town01"
  int style = 0;           // 0 Town01, 1 Town02: renderers pick palettes by (style, style_id)
  double unit_m = 8.215;   // graph unit
  double lane_width_m = 4.0;
  double sidewalk_width_m = 3.0;
  double junction_half_m = 7.0;  // lane width + sidewalk width
  Vec2 min_corner, max_corner;   // bounds of everything static

  std::vector<RoadNode> nodes;
  std::vector<RoadEdge> edges;
  std::vector<Lane> lanes;
  std::vector<Junction> junctions;
  std::vector<TrafficLightHead> light_heads;
  std::vector<GroundQuad> ground;
  std::vector<StaticObject> objects;
  std::vector<WalkNode> walk_nodes;
  std::vector<WalkLink> walk_links;
  // Per road edge: the two sidewalk links along it (−1 if none), for jaywalking across it.
  std::vector<std::array<int, 2>> edge_walk_links;
  StaticGrid grid;

  // Calls fn(const StaticObject&) for every collidable object whose grid cell touches the
  // disc (center, radius). An object may be visited once per touched cell.
  template <typename Fn>
  void ForEachStaticNear(Vec2 center, double radius, Fn&& fn) const {
    const int x0 = CellX(center.x - radius), x1 = CellX(center.x + radius);
    const int y0 = CellY(center.y - radius), y1 = CellY(center.y + radius);
    for (int cy = y0; cy <= y1; ++cy)
      for (int cx = x0; cx <= x1; ++cx) {
        const int c = cy * grid.nx + cx;
        for (int k = grid.cell_begin[c]; k < grid.cell_begin[c + 1]; ++k) fn(objects[grid.items[k]]);
      }
  }
  int CellX(double x) const;
  int CellY(double y) const;

  // The nearest road lane position to p among lanes whose direction is within 90° of yaw.
  // Returns the lane index (or -1 if none within max_dist_m) and sets *s_m.
  int NearestRoadLane(Vec2 p, double yaw_rad, double max_dist_m, double* s_m) const;
  // Whether p is on the paved road (road quads or junction area), not sidewalk or off-road.
  bool OnRoad(Vec2 p) const;
};

// Builds a town from the embedded graphs: "Town01" or "Town02". The same name always gives
// the same town (the layout and dressing are seeded by the name). NotFound for another name.
Result<std::shared_ptr<const Town>> LoadTown(std::string_view name);
// "Town01", "Town02".
std::vector<std::string> TownNames();

}  // namespace vabs::sim
