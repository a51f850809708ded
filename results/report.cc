// Builds the study's tables from the statistics views and renders them.
#include "results/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>

#include "results/schedule.h"
#include "results/statistics.h"
#include "shared/proto/study.pb.h"
#include "shared/rng.h"
#include "shared/textproto.h"

namespace vabs::results {
namespace {

using nlohmann::json;

std::optional<double> OptDouble(const Statement& st, int col) {
  if (st.ColumnIsNull(col)) return std::nullopt;
  return st.ColumnDouble(col);
}

json OptJson(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
std::string OptFixed2(const std::optional<double>& v) { return v ? Fixed2(*v) : "-"; }

std::string DensityLetter(const std::string& density) {
  if (density == "empty") return "E";
  if (density == "regular") return "R";
  if (density == "dense") return "D";
  if (density == "overall") return "O";
  return density;
}

int DensityOrder(const std::string& density) {
  if (density == "empty") return 1;
  if (density == "regular") return 2;
  if (density == "dense") return 3;
  if (density == "overall") return 4;
  return 5;
}

std::string SplitLabel(const std::string& split) {
  return split.empty() ? "all weathers" : split + " weather";
}

// (variant, town, weather split): one block of Table II.
struct BlockKey {
  std::string variant, town, split;
  auto operator<=>(const BlockKey&) const = default;
};

// Variants in study order: the annotation_cost rows (written at registration), then jobs,
// then episodes, so a table lists them as the spec does.
Result<std::vector<std::string>> VariantOrder(Db& db) {
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT variant FROM ("
                 " SELECT variant, rowid AS o FROM annotation_cost"
                 " UNION ALL SELECT variant, 1000000000 + rowid FROM jobs WHERE variant != ''"
                 " UNION ALL SELECT variant, 2000000000 + rowid FROM episodes)"
                 " GROUP BY variant ORDER BY min(o), variant"));
  std::vector<std::string> order;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    order.push_back(st.ColumnText(0));
  }
  return order;
}

// Table I from the annotation_cost rows, or computed from the registered spec if the
// coordinator has not written them.
Result<Table> BuildTableI(Db& db) {
  Table t;
  t.id = "table1";
  t.title = "Table I: annotation cost per variant";
  t.headers = {"Variant", "Kind", "Classes", "Labeled images", "s / image / class", "Cost (hours)"};
  t.note = "Fine masks 300 s per image per class, boxes / coarse polygons 20 s (Zlateski et al.).";
  std::vector<std::pair<std::string, AnnotationCost>> costs;  // (study, cost)
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT coalesce(s.name, ''), a.variant, a.kind, a.classes, a.images, "
                 "a.seconds_per_unit, a.hours FROM annotation_cost a "
                 "LEFT JOIN studies s ON s.id = a.study_id ORDER BY a.study_id, a.rowid"));
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    costs.push_back({st.ColumnText(0),
                     {st.ColumnText(1), st.ColumnText(2), static_cast<int>(st.ColumnInt(3)),
                      static_cast<int>(st.ColumnInt(4)), st.ColumnDouble(5), st.ColumnDouble(6)}});
  }
  if (costs.empty()) {
    VABS_ASSIGN_OR_RETURN(Statement specs,
                          db.Prepare("SELECT name, spec_text FROM studies ORDER BY id"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, specs.Step());
      if (!row) break;
      proto::StudySpec spec;
      if (!ParseTextProto(specs.ColumnText(1), "studies[" + specs.ColumnText(0) + "]", &spec)
               .ok()) {
        continue;  // an unreadable spec leaves Table I empty rather than failing the report
      }
      for (const auto& v : spec.variant()) {
        auto c = AnnotationCostOf(v);
        if (c.ok()) costs.push_back({specs.ColumnText(0), *c});
      }
    }
  }
  // Two studies in one file may share variant names: then each row says whose it is.
  std::set<std::string> studies;
  for (const auto& [study, c] : costs) studies.insert(study);
  const bool by_study = studies.size() > 1;
  if (by_study) t.headers.insert(t.headers.begin(), "Study");
  for (const auto& [study, c] : costs) {
    char hours[32];
    std::snprintf(hours, sizeof hours, "%.1f", c.hours);
    std::vector<std::string> row = {c.variant,
                                    c.kind,
                                    std::to_string(c.classes),
                                    std::to_string(c.images),
                                    FormatRate(c.seconds_per_unit),
                                    hours};
    if (by_study) row.insert(row.begin(), study);
    t.rows.push_back(std::move(row));
    t.records.push_back({{"study", study},
                         {"variant", c.variant},
                         {"kind", c.kind},
                         {"classes", c.classes},
                         {"images", c.images},
                         {"seconds_per_image_class", c.seconds_per_unit},
                         {"hours", c.hours}});
  }
  return t;
}

struct StatsRow {
  std::string variant, town, split, density;
  int seeds = 0, planned = 0, failed = 0;
  double mean = 0;
  std::optional<double> std, cv, ci95;
  double collision = 0, timeout = 0, vehicle = 0, pedestrian = 0, static_ = 0;
  double hit_while_stopped = 0;  // collisions while the ego stood still, % of episodes
};

Result<std::vector<StatsRow>> ReadSeedStats(Db& db) {
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT variant, town, weather_split, density, seeds,"
                 " coalesce(planned_seeds, seeds), coalesce(failed_seeds, 0), mean, std, cv,"
                 " ci95, collision, timeout, collision_vehicle, collision_pedestrian,"
                 " collision_static FROM seed_stats"));
  std::vector<StatsRow> rows;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    // A cell with no finished seed (seeds = 0, mean NULL) is built from planned_cells below.
    if (st.ColumnInt(4) == 0) continue;
    StatsRow r;
    r.variant = st.ColumnText(0);
    r.town = st.ColumnText(1);
    r.split = st.ColumnText(2);
    r.density = st.ColumnText(3);
    r.seeds = static_cast<int>(st.ColumnInt(4));
    r.planned = static_cast<int>(st.ColumnInt(5));
    r.failed = static_cast<int>(st.ColumnInt(6));
    r.mean = st.ColumnDouble(7);
    r.std = OptDouble(st, 8);
    r.cv = OptDouble(st, 9);
    r.ci95 = OptDouble(st, 10);
    r.collision = st.ColumnDouble(11);
    r.timeout = st.ColumnDouble(12);
    r.vehicle = st.ColumnDouble(13);
    r.pedestrian = st.ColumnDouble(14);
    r.static_ = st.ColumnDouble(15);
    rows.push_back(std::move(r));
  }
  // Collisions that hit a standing ego (the world's fault, not the agent's), as a % of the
  // episodes: per model the mean over its repetitions, then the mean over training seeds, as
  // seed_stats averages the other rates. Study files before schema v3 have no such column.
  auto has_column = db.Prepare("SELECT hit_while_stopped FROM episodes LIMIT 0");
  if (!has_column.ok()) return rows;
  VABS_ASSIGN_OR_RETURN(
      Statement hs,
      db.Prepare("WITH runs AS (SELECT variant, training_seed, town, weather_split,"
                 " lower(density) AS density, repetition,"
                 " 100.0 * sum(hit_while_stopped != 0 AND outcome LIKE 'collision%') / count(*) AS r"
                 " FROM episodes GROUP BY 1, 2, 3, 4, 5, 6),"
                 " seeds AS (SELECT variant, training_seed, town, weather_split, density, avg(r) AS r"
                 " FROM runs GROUP BY 1, 2, 3, 4, 5),"
                 " overall AS (SELECT variant, training_seed, town, weather_split, avg(r) AS r"
                 " FROM seeds GROUP BY 1, 2, 3, 4)"
                 " SELECT variant, town, weather_split, density, avg(r) FROM seeds"
                 " GROUP BY 1, 2, 3, 4"
                 " UNION ALL SELECT variant, town, weather_split, 'overall', avg(r) FROM overall"
                 " GROUP BY 1, 2, 3"));
  std::map<std::tuple<std::string, std::string, std::string, std::string>, double> hit;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, hs.Step());
    if (!row) break;
    hit[{hs.ColumnText(0), hs.ColumnText(1), hs.ColumnText(2), hs.ColumnText(3)}] =
        hs.ColumnDouble(4);
  }
  for (StatsRow& r : rows) {
    auto it = hit.find({r.variant, r.town, r.split, r.density});
    if (it != hit.end()) r.hit_while_stopped = it->second;
  }
  return rows;
}

std::string SeedsCell(int finished, int planned, int failed) {
  std::string s = std::to_string(finished) + "/" + std::to_string(planned) + " seeds";
  if (failed > 0) s += " (" + std::to_string(failed) + " failed)";
  return s;
}

// Table II: one block per (variant, town, weather split), rows E / R / D / O.
Result<std::vector<Table>> BuildTableII(Db& db, const std::vector<std::string>& variants,
                                         const std::vector<StatsRow>& stats) {
  // Planned seeds and densities per block, from the jobs and the episodes.
  std::map<BlockKey, std::set<int64_t>> seeds;
  std::map<BlockKey, std::set<std::string>> densities;
  std::map<std::pair<BlockKey, std::string>, std::set<int64_t>> failed;
  {
    VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                   "training_seed, state FROM planned_cells"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      BlockKey key{st.ColumnText(0), st.ColumnText(1), st.ColumnText(2)};
      seeds[key].insert(st.ColumnInt(4));
      densities[key].insert(st.ColumnText(3));
      if (st.ColumnText(5) == "failed") failed[{key, st.ColumnText(3)}].insert(st.ColumnInt(4));
    }
  }
  std::map<std::pair<BlockKey, std::string>, std::map<int64_t, double>> per_seed;
  {
    VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                   "training_seed, success FROM seed_rates_all"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      BlockKey key{st.ColumnText(0), st.ColumnText(1), st.ColumnText(2)};
      per_seed[{key, st.ColumnText(3)}][st.ColumnInt(4)] = st.ColumnDouble(5);
    }
  }
  std::map<std::pair<BlockKey, std::string>, const StatsRow*> stats_by_cell;
  for (const auto& r : stats) stats_by_cell[{{r.variant, r.town, r.split}, r.density}] = &r;

  auto rank = [&](const std::string& v) {
    return std::find(variants.begin(), variants.end(), v) - variants.begin();
  };
  std::vector<BlockKey> blocks;
  for (const auto& [key, unused] : seeds) blocks.push_back(key);
  std::sort(blocks.begin(), blocks.end(), [&](const BlockKey& a, const BlockKey& b) {
    return std::tuple(rank(a.variant), a.town, a.split) <
           std::tuple(rank(b.variant), b.town, b.split);
  });

  std::vector<Table> tables;
  for (const auto& key : blocks) {
    Table t;
    t.id = "table2";
    t.title = "Table II: " + key.variant + " - " + key.town + ", " + SplitLabel(key.split) +
              " - success rate (%) per training seed";
    t.headers = {"Task"};
    for (int64_t s : seeds[key]) t.headers.push_back("Seed " + std::to_string(s));
    for (const char* h : {"Mean", "Std", "CV", "95% CI", "Seeds"}) t.headers.push_back(h);
    std::vector<std::string> rows(densities[key].begin(), densities[key].end());
    std::sort(rows.begin(), rows.end(),
              [](const auto& a, const auto& b) { return DensityOrder(a) < DensityOrder(b); });
    rows.push_back("overall");
    for (const auto& density : rows) {
      const auto cell = std::make_pair(key, density);
      std::vector<std::string> cells = {DensityLetter(density)};
      json values = json::object();
      for (int64_t s : seeds[key]) {
        auto it = per_seed[cell].find(s);
        const bool seed_failed = density == "overall" ? false : failed[cell].count(s) > 0;
        if (it != per_seed[cell].end()) {
          cells.push_back(FormatRate(it->second));
          values[std::to_string(s)] = it->second;
        } else {
          cells.push_back(seed_failed ? "failed" : "-");
          values[std::to_string(s)] = nullptr;
        }
      }
      json record = {{"variant", key.variant},         {"town", key.town},
                     {"weather_split", key.split},     {"density", density},
                     {"task", DensityLetter(density)}, {"per_seed", values}};
      auto it = stats_by_cell.find(cell);
      if (it != stats_by_cell.end()) {
        const StatsRow& r = *it->second;
        cells.push_back(Fixed2(r.mean));
        cells.push_back(OptFixed2(r.std));
        cells.push_back(OptFixed2(r.cv));
        cells.push_back(r.ci95 ? "±" + Fixed2(*r.ci95) : "-");
        cells.push_back(SeedsCell(r.seeds, r.planned, r.failed));
        record.update({{"mean", r.mean},
                       {"std", OptJson(r.std)},
                       {"cv", OptJson(r.cv)},
                       {"ci95", OptJson(r.ci95)},
                       {"seeds", r.seeds},
                       {"planned_seeds", r.planned},
                       {"failed_seeds", r.failed}});
      } else {
        for (int i = 0; i < 4; ++i) cells.push_back("-");
        const int n_failed = static_cast<int>(failed[cell].size());
        cells.push_back(SeedsCell(0, static_cast<int>(seeds[key].size()), n_failed));
        record.update({{"mean", nullptr},
                       {"std", nullptr},
                       {"cv", nullptr},
                       {"ci95", nullptr},
                       {"seeds", 0},
                       {"planned_seeds", seeds[key].size()},
                       {"failed_seeds", n_failed}});
      }
      t.rows.push_back(std::move(cells));
      t.records.push_back(std::move(record));
    }
    t.note =
        "Std is the sample standard deviation (n - 1) across training seeds, CV = std / "
        "mean, 95% CI the half-width of the t interval of the mean; O is the mean of the "
        "densities of each seed.";
    tables.push_back(std::move(t));
  }
  return tables;
}

// Table III: per variant, its best model (highest mean success) over evaluation repetitions.
Result<Table> BuildTableIII(Db& db, const std::vector<std::string>& variants) {
  Table t;
  t.id = "table3";
  t.title = "Table III: success rate (%) over evaluation repetitions of one model, mean ± std";
  t.headers = {"Variant", "Model", "Town", "Weather", "E", "R", "D", "Repetitions"};
  t.note =
      "Model: the variant's training seed with the highest mean success (the paper's "
      "best model); this spread is evaluation noise only, not training-seed variance.";
  struct Cell {
    double mean;
    std::optional<double> std;
    int reps;
  };
  // variant -> seed -> (town, split) -> density -> cell
  std::map<
      std::string,
      std::map<int64_t, std::map<std::pair<std::string, std::string>, std::map<std::string, Cell>>>>
      cells;
  VABS_ASSIGN_OR_RETURN(Statement st,
                        db.Prepare("SELECT variant, training_seed, town, weather_split, density,"
                                   " repetitions, mean, std FROM repetition_stats"));
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    cells[st.ColumnText(0)][st.ColumnInt(1)][{st.ColumnText(2), st.ColumnText(3)}][st.ColumnText(
        4)] = {st.ColumnDouble(6), OptDouble(st, 7), static_cast<int>(st.ColumnInt(5))};
  }
  for (const auto& variant : variants) {
    auto vit = cells.find(variant);
    if (vit == cells.end()) continue;
    // The best model: the highest mean over all its cells; ties go to the lowest seed.
    int64_t best_seed = 0;
    double best = -1;
    for (const auto& [seed, conditions] : vit->second) {
      double sum = 0;
      int n = 0;
      for (const auto& [cond, by_density] : conditions) {
        for (const auto& [density, c] : by_density) {
          sum += c.mean;
          ++n;
        }
      }
      if (n > 0 && sum / n > best) {
        best = sum / n;
        best_seed = seed;
      }
    }
    for (const auto& [cond, by_density] : vit->second[best_seed]) {
      std::vector<std::string> row = {variant, "seed " + std::to_string(best_seed), cond.first,
                                      SplitLabel(cond.second)};
      json record = {{"variant", variant},
                     {"training_seed", best_seed},
                     {"town", cond.first},
                     {"weather_split", cond.second}};
      int reps = 0;
      for (const char* density : {"empty", "regular", "dense"}) {
        auto it = by_density.find(density);
        if (it == by_density.end()) {
          row.push_back("-");
          record[density] = nullptr;
          continue;
        }
        const Cell& c = it->second;
        reps = std::max(reps, c.reps);
        row.push_back(c.std ? Fixed2(c.mean) + " ± " + Fixed2(*c.std) : Fixed2(c.mean));
        record[density] = {{"mean", c.mean}, {"std", OptJson(c.std)}, {"repetitions", c.reps}};
      }
      row.push_back(std::to_string(reps));
      record["repetitions"] = reps;
      t.rows.push_back(std::move(row));
      t.records.push_back(std::move(record));
    }
  }
  return t;
}

// The success / collision / timeout breakdown (Figs. 3, 5, 6), mean over training seeds.
Table BuildBreakdown(const std::vector<std::string>& variants, std::vector<StatsRow> stats,
                     std::vector<Bar>* bars) {
  Table t;
  t.id = "breakdown";
  t.title = "Success / collision / timeout (%), mean over training seeds (Figs. 3, 5, 6)";
  t.headers = {"Variant", "Town",    "Weather",    "Task",   "Success", "Collision",
               "Timeout", "Vehicle", "Pedestrian", "Static", "Hit stopped", "Seeds"};
  auto rank = [&](const std::string& v) {
    return std::find(variants.begin(), variants.end(), v) - variants.begin();
  };
  std::sort(stats.begin(), stats.end(), [&](const StatsRow& a, const StatsRow& b) {
    return std::tuple(a.town, a.split, rank(a.variant), DensityOrder(a.density)) <
           std::tuple(b.town, b.split, rank(b.variant), DensityOrder(b.density));
  });
  for (const auto& r : stats) {
    t.rows.push_back({r.variant, r.town, SplitLabel(r.split), DensityLetter(r.density),
                      Fixed2(r.mean), Fixed2(r.collision), Fixed2(r.timeout), Fixed2(r.vehicle),
                      Fixed2(r.pedestrian), Fixed2(r.static_), Fixed2(r.hit_while_stopped),
                      SeedsCell(r.seeds, r.planned, r.failed)});
    t.records.push_back({{"variant", r.variant},
                         {"town", r.town},
                         {"weather_split", r.split},
                         {"density", r.density},
                         {"success", r.mean},
                         {"collision", r.collision},
                         {"timeout", r.timeout},
                         {"collision_vehicle", r.vehicle},
                         {"collision_pedestrian", r.pedestrian},
                         {"collision_static", r.static_},
                         {"hit_while_stopped", r.hit_while_stopped},
                         {"seeds", r.seeds},
                         {"planned_seeds", r.planned},
                         {"failed_seeds", r.failed}});
    bars->push_back(
        {r.variant, r.town, r.split, r.density, r.mean, r.collision, r.timeout, r.seeds});
  }
  return t;
}

// A perception metric's name split into where it was measured (the scope: "town02_test",
// "town02_test/weather10", "control/camera_left"; "" for none) and what it measures
// ("miou", "iou/lane_marking", "ap50/vehicle", ...).
std::pair<std::string, std::string> SplitPerceptionMetric(const std::string& name) {
  for (const char* kind : {"iou/", "seg_iou/", "ap50/", "ap/"}) {
    const std::string k = kind;
    if (name.rfind(k, 0) == 0) return {"", name};
    const size_t at = name.rfind("/" + k);
    if (at != std::string::npos) return {name.substr(0, at), name.substr(at + 1)};
  }
  const size_t slash = name.rfind('/');
  if (slash == std::string::npos) return {"", name};
  return {name.substr(0, slash), name.substr(slash + 1)};
}

// Column order of the perception table: the summaries, then every class, then the detector.
int PerceptionColumnRank(const std::string& metric) {
  static const std::vector<std::string> kOrder = {
      "miou",           "iou/road_or_lane_marking", "iou/road",       "iou/lane_marking",
      "iou/vehicle",    "iou/pedestrian",           "iou/green_light", "iou/red_light",
      "iou/sidewalk",   "seg_iou/road",             "seg_iou/lane_marking", "map50",
      "ap50/vehicle",   "ap50/pedestrian",          "ap50/green_light", "ap50/red_light"};
  const auto it = std::find(kOrder.begin(), kOrder.end(), metric);
  if (it != kOrder.end()) return static_cast<int>(it - kOrder.begin());
  return metric.rfind("iou/", 0) == 0 ? 9 : 100;  // other classes after sidewalk; the rest last
}

std::string PerceptionHeader(const std::string& metric) {
  if (metric == "miou") return "mIoU";
  if (metric == "map50") return "mAP50";
  if (metric == "iou/road_or_lane_marking") return "road∪lane";
  for (const auto& [prefix, shown] : std::vector<std::pair<std::string, std::string>>{
           {"iou/", ""}, {"seg_iou/", "seg "}, {"ap50/", "AP50 "}, {"ap/", "AP "}}) {
    if (metric.rfind(prefix, 0) == 0) return shown + metric.substr(prefix.size());
  }
  return metric;
}

// The perception models' metrics per variant and scope: one row per (variant, where measured:
// the held-out sets, per weather and per camera, and the control set the abstraction labelled),
// one column per metric (mIoU, every class's IoU, the detector's AP), each the mean over
// perception seeds (± the sample std, registered stddev_samp aggregate, when there are two).
Result<Table> BuildPerception(Db& db, const std::vector<std::string>& variants) {
  Table t;
  t.id = "perception";
  t.title = "Perception: IoU per class and detector AP per variant, where measured";
  t.note = "town02_test: held-out Town02 frames in the test weathers; town01_train: held-out "
           "Town01 frames in the train weathers (never training images); control: the "
           "abstraction of the policy's own training frames. Mean over perception seeds (± std).";
  VABS_ASSIGN_OR_RETURN(Statement st,
                        db.Prepare("SELECT variant, name, avg(value), stddev_samp(value), "
                                   "count(*) FROM perception_metrics GROUP BY variant, name "
                                   "ORDER BY variant, name"));
  struct Cell {
    double mean;
    std::optional<double> sd;
    int seeds;
  };
  // (variant rank, variant, scope) -> metric -> cell
  std::map<std::tuple<size_t, std::string, std::string>, std::map<std::string, Cell>> rows;
  std::map<std::string, int> columns;  // metric -> rank
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    const std::string variant = st.ColumnText(0);
    const size_t rank = std::find(variants.begin(), variants.end(), variant) - variants.begin();
    const auto [scope, metric] = SplitPerceptionMetric(st.ColumnText(1));
    const Cell cell{st.ColumnDouble(2), OptDouble(st, 3), static_cast<int>(st.ColumnInt(4))};
    rows[{rank, variant, scope}][metric] = cell;
    columns.emplace(metric, PerceptionColumnRank(metric));
    t.records.push_back({{"variant", variant},
                         {"scope", scope},
                         {"metric", metric},
                         {"mean", cell.mean},
                         {"std", OptJson(cell.sd)},
                         {"seeds", cell.seeds}});
  }
  std::vector<std::string> order;
  for (const auto& [metric, rank] : columns) order.push_back(metric);
  std::stable_sort(order.begin(), order.end(), [&](const std::string& a, const std::string& b) {
    return columns[a] < columns[b];
  });
  t.headers = {"Variant", "Measured on"};
  for (const auto& m : order) t.headers.push_back(PerceptionHeader(m));
  t.headers.push_back("Seeds");
  for (const auto& [key, cells] : rows) {
    std::vector<std::string> r = {std::get<1>(key), std::get<2>(key).empty() ? "-" : std::get<2>(key)};
    int seeds = 0;
    for (const auto& m : order) {
      const auto it = cells.find(m);
      if (it == cells.end()) {
        r.push_back("");
        continue;
      }
      char text[64];
      if (it->second.sd) {
        std::snprintf(text, sizeof text, "%.3f ± %.3f", it->second.mean, *it->second.sd);
      } else {
        std::snprintf(text, sizeof text, "%.3f", it->second.mean);
      }
      r.push_back(text);
      seeds = std::max(seeds, it->second.seeds);
    }
    r.push_back(std::to_string(seeds));
    t.rows.push_back(std::move(r));
  }
  return t;
}

// Per-seed success of every (variant, town, weather split, density) cell, O rows included:
// cell -> training seed -> rate.
using SeedValues = std::map<std::tuple<std::string, std::string, std::string>,
                            std::map<int64_t, double>>;  // (town, split, density) -> seeds
Result<std::map<std::string, SeedValues>> ReadSeedValues(Db& db) {
  VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT variant, town, weather_split, density, "
                                                 "training_seed, success FROM seed_rates_all"));
  std::map<std::string, SeedValues> out;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    out[st.ColumnText(0)][{st.ColumnText(1), st.ColumnText(2), st.ColumnText(3)}]
       [st.ColumnInt(4)] = st.ColumnDouble(5);
  }
  return out;
}

std::string Interval(const std::optional<double>& lo, const std::optional<double>& hi) {
  return lo && hi ? "[" + Fixed2(*lo) + ", " + Fixed2(*hi) + "]" : "-";
}

// The comparison of variant `a` against `b`, one row per cell that either has seeds in.
Table ComparisonTable(const std::string& a, const std::string& b,
                      const std::map<std::string, SeedValues>& values) {
  Table t;
  t.id = "comparison";
  t.title = "Comparison: " + a + " - " + b + ", difference of mean success rate (points)";
  t.headers = {"Town",           "Weather",       "Task",         "Mean " + a,
               "Mean " + b,      "Diff",          "Welch 95% CI", "Welch df",
               "Bootstrap 95% CI", "P(" + a + " > " + b + ")", "Seeds", "Seeds needed"};
  t.note =
      "Diff = mean(" + a + ") - mean(" + b +
      ") across training seeds. Welch: t interval with Welch-Satterthwaite df. Bootstrap: "
      "percentile interval of " + std::to_string(kBootstrapResamples) +
      " stratified resamples (each variant's seeds resampled with replacement; seeded, "
      "deterministic). P(A > B): share of all seed pairs where A beats B, ties 1/2. Seeds "
      "needed: smallest n per side with t(0.975, df(n)) * sqrt((sA^2 + sB^2) / n) < |Diff|, "
      "df(n) = (n - 1) (sA^2 + sB^2)^2 / (sA^4 + sB^4): the Welch interval would exclude 0 if "
      "the observed difference and spreads held (about 50 % power, not a power analysis).";
  static const SeedValues kNone;
  const auto ita = values.find(a), itb = values.find(b);
  const SeedValues& va = ita == values.end() ? kNone : ita->second;
  const SeedValues& vb = itb == values.end() ? kNone : itb->second;
  std::set<std::tuple<std::string, std::string, std::string>> cells;
  for (const auto& [cell, unused] : va) cells.insert(cell);
  for (const auto& [cell, unused] : vb) cells.insert(cell);
  std::vector<std::tuple<std::string, std::string, std::string>> order(cells.begin(), cells.end());
  std::sort(order.begin(), order.end(), [](const auto& x, const auto& y) {
    return std::tuple(std::get<0>(x), std::get<1>(x), DensityOrder(std::get<2>(x))) <
           std::tuple(std::get<0>(y), std::get<1>(y), DensityOrder(std::get<2>(y)));
  });
  for (const auto& cell : order) {
    const auto& [town, split, density] = cell;
    std::vector<double> xa, xb;
    if (auto it = va.find(cell); it != va.end()) {
      for (const auto& [seed, v] : it->second) xa.push_back(v);
    }
    if (auto it = vb.find(cell); it != vb.end()) {
      for (const auto& [seed, v] : it->second) xb.push_back(v);
    }
    // A seed per cell, so that each row's bootstrap is reproducible on its own.
    const uint64_t seed = DeriveSeed(HashName(a + "\n" + b),
                                     HashName(town + "\n" + split + "\n" + density));
    const Comparison c = Compare(xa, xb, seed);
    const bool both = c.n_a > 0 && c.n_b > 0;
    std::string needed = "-";
    if (c.seeds_needed) {
      needed = (c.seeds_needed_capped ? "> " : "") + std::to_string(*c.seeds_needed);
    }
    char df[32] = "-", poi[32] = "-";
    if (c.welch_df) std::snprintf(df, sizeof df, "%.1f", *c.welch_df);
    if (c.p_improvement) std::snprintf(poi, sizeof poi, "%.2f", *c.p_improvement);
    t.rows.push_back({town, SplitLabel(split), DensityLetter(density),
                      c.n_a > 0 ? Fixed2(c.mean_a) : "-", c.n_b > 0 ? Fixed2(c.mean_b) : "-",
                      both ? Fixed2(c.diff) : "-", Interval(c.welch_lo, c.welch_hi), df,
                      Interval(c.boot_lo, c.boot_hi), poi,
                      std::to_string(c.n_a) + " / " + std::to_string(c.n_b), needed});
    t.records.push_back(
        {{"variant_a", a},
         {"variant_b", b},
         {"town", town},
         {"weather_split", split},
         {"density", density},
         {"task", DensityLetter(density)},
         {"seeds_a", c.n_a},
         {"seeds_b", c.n_b},
         {"mean_a", c.n_a > 0 ? json(c.mean_a) : json(nullptr)},
         {"mean_b", c.n_b > 0 ? json(c.mean_b) : json(nullptr)},
         {"diff", both ? json(c.diff) : json(nullptr)},
         {"welch", {{"lo", OptJson(c.welch_lo)}, {"hi", OptJson(c.welch_hi)},
                    {"df", OptJson(c.welch_df)}}},
         {"bootstrap", {{"lo", OptJson(c.boot_lo)}, {"hi", OptJson(c.boot_hi)},
                        {"resamples", c.resamples}}},
         {"p_improvement", OptJson(c.p_improvement)},
         {"seeds_needed_per_side", c.seeds_needed ? json(*c.seeds_needed) : json(nullptr)},
         {"seeds_needed_capped", c.seeds_needed_capped}});
  }
  return t;
}

// Adaptive seeds: each training seed the coordinator added, and why; no table without any.
Result<std::optional<Table>> BuildSeedDecisions(Db& db) {
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT d.variant, d.training_seed, d.town, d.weather_split, d.density, d.ci95,"
                 " d.target, d.seeds_finished, d.decided_at, d.message, s.name FROM"
                 " seed_decisions d JOIN studies s ON s.id = d.study_id ORDER BY d.rowid"));
  Table t;
  t.id = "seed_decisions";
  t.title = "Adaptive seeds: training seeds added while the 95% CI was wider than the target";
  t.headers = {"Variant", "Seed added", "Widest cell", "95% CI", "Target", "Finished seeds",
               "Decision"};
  t.note =
      "The coordinator adds seeds to a variant once all its evaluations have ended and the "
      "95% CI half-width of its success rate (points, across training seeds) in some cell is "
      "above seeds.ci95_below, as many as that cell's spread says are needed, up to seeds.max.";
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    const std::optional<double> ci = OptDouble(st, 5);
    const std::string cell = st.ColumnText(2) + " " + SplitLabel(st.ColumnText(3)) + " " +
                             DensityLetter(st.ColumnText(4));
    t.rows.push_back({st.ColumnText(0), std::to_string(st.ColumnInt(1)), cell,
                      ci ? "±" + Fixed2(*ci) : "-", "±" + Fixed2(st.ColumnDouble(6)),
                      std::to_string(st.ColumnInt(7)), st.ColumnText(9)});
    t.records.push_back({{"study", st.ColumnText(10)},
                         {"variant", st.ColumnText(0)},
                         {"training_seed", st.ColumnInt(1)},
                         {"town", st.ColumnText(2)},
                         {"weather_split", st.ColumnText(3)},
                         {"density", st.ColumnText(4)},
                         {"ci95", OptJson(ci)},
                         {"target", st.ColumnDouble(6)},
                         {"seeds_finished", st.ColumnInt(7)},
                         {"decided_at", st.ColumnText(8)},
                         {"message", st.ColumnText(9)}});
  }
  if (t.rows.empty()) return std::optional<Table>();
  return std::optional<Table>(std::move(t));
}

// Makespan against its lower bound, one row per finished study; no table before one finished.
Result<std::optional<Table>> BuildSchedule(Db& db) {
  VABS_ASSIGN_OR_RETURN(std::vector<ScheduleSummary> summaries, ReadScheduleSummaries(db));
  if (summaries.empty()) return std::optional<Table>();
  Table t;
  t.id = "schedule";
  t.title = "Schedule: makespan against its lower bound";
  t.headers = {"Study",        "Jobs run",   "Makespan (s)",  "Job time (s)", "Worker threads",
               "Work bound (s)", "Critical path (s)", "Lower bound (s)", "Ratio"};
  auto seconds = [](double s) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.1f", s);
    return std::string(buf);
  };
  std::string paths;
  for (const auto& s : summaries) {
    char ratio[32];
    std::snprintf(ratio, sizeof ratio, "%.3f", s.ratio);
    t.rows.push_back({s.study, std::to_string(s.jobs_run), seconds(s.makespan_s),
                      seconds(s.job_seconds), std::to_string(s.worker_threads),
                      seconds(s.work_bound_s), seconds(s.critical_path_s),
                      seconds(s.lower_bound_s), ratio});
    t.records.push_back(ScheduleJson(s));
    std::string path;
    for (const auto& stage : s.critical_path) path += (path.empty() ? "" : " > ") + stage;
    paths += " Critical path of " + s.study + ": " + (path.empty() ? "-" : path) + ".";
  }
  t.note =
      "Lower bound = max(job time / worker threads, critical path), where job time is the sum "
      "of the jobs' measured wall_s, worker threads the most registered at once, and the "
      "critical path the longest input-to-dependent chain by measured wall_s; makespan runs "
      "from the first job handed out to the last result." + paths;
  return std::optional<Table>(std::move(t));
}

Result<std::vector<Curve>> ReadCurves(Db& db) {
  // The job's stage tells a policy's curve from its variant's perception net's.
  VABS_ASSIGN_OR_RETURN(
      Statement st,
      db.Prepare("SELECT c.variant, c.training_seed, c.step, c.loss,"
                 " coalesce(j.stage, 'train_policy') AS stage"
                 " FROM training_curves c LEFT JOIN jobs j ON j.key = c.job_key"
                 " ORDER BY stage, c.variant, c.training_seed, c.step"));
  std::vector<Curve> curves;
  while (true) {
    VABS_ASSIGN_OR_RETURN(bool row, st.Step());
    if (!row) break;
    if (curves.empty() || curves.back().variant != st.ColumnText(0) ||
        curves.back().training_seed != st.ColumnInt(1) || curves.back().stage != st.ColumnText(4)) {
      curves.push_back({st.ColumnText(0), st.ColumnInt(1), st.ColumnText(4), {}});
    }
    curves.back().points.emplace_back(st.ColumnInt(2), st.ColumnDouble(3));
  }
  // Keep at most ~200 points a curve (every k-th, and always the last).
  for (auto& c : curves) {
    const size_t k = c.points.size() / 200 + 1;
    if (k == 1) continue;
    std::vector<std::pair<int64_t, double>> kept;
    for (size_t i = 0; i < c.points.size(); i += k) kept.push_back(c.points[i]);
    if (kept.back() != c.points.back()) kept.push_back(c.points.back());
    c.points = std::move(kept);
  }
  return curves;
}

std::string Escape(const std::string& s, const std::string& specials,
                   const std::vector<std::string>& replacements) {
  std::string out;
  for (char ch : s) {
    const auto pos = specials.find(ch);
    if (pos == std::string::npos) {
      out += ch;
    } else {
      out += replacements[pos];
    }
  }
  return out;
}

std::string HtmlEscape(const std::string& s) {
  return Escape(s, "<>&\"", {"&lt;", "&gt;", "&amp;", "&quot;"});
}

std::string LatexEscape(const std::string& s) {
  std::string out = Escape(s, "_%&#$", {"\\_", "\\%", "\\&", "\\#", "\\$"});
  size_t pos;
  while ((pos = out.find("±")) != std::string::npos) out.replace(pos, 2, "$\\pm$");
  return out;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  return "\"" + Escape(s, "\"", {"\"\""}) + "\"";
}

// Display width of UTF-8 text: its code points (the report's text has no wide characters).
size_t Utf8Width(const std::string& s) {
  size_t n = 0;
  for (unsigned char ch : s) n += (ch & 0xC0) != 0x80;
  return n;
}

bool LooksNumeric(const std::string& s) {
  return !s.empty() && (std::isdigit(static_cast<unsigned char>(s[0])) || s.rfind("±", 0) == 0);
}

// --- SVG charts ---------------------------------------------------------------------------

const char* kSuccessColour = "#2e7d32";
const char* kCollisionColour = "#c62828";
const char* kTimeoutColour = "#8d6e63";

// Stacked bars of one (town, weather split): one group per variant, one bar per density.
std::string StackedBarsSvg(const std::vector<Bar>& bars, const std::string& title) {
  const int bar_w = 22, gap = 4, group_gap = 18, height = 160, top = 24, left = 34;
  std::vector<std::string> variants;
  for (const auto& b : bars) {
    if (std::find(variants.begin(), variants.end(), b.variant) == variants.end()) {
      variants.push_back(b.variant);
    }
  }
  int x = left;
  std::ostringstream body;
  for (const auto& v : variants) {
    const int group_x = x;
    for (const auto& b : bars) {
      if (b.variant != v) continue;
      double y = top + height;
      const std::pair<double, const char*> parts[] = {{b.success, kSuccessColour},
                                                      {b.collision, kCollisionColour},
                                                      {b.timeout, kTimeoutColour}};
      const char* names[] = {"success", "collision", "timeout"};
      for (int i = 0; i < 3; ++i) {
        const double h = std::clamp(parts[i].first, 0.0, 100.0) / 100.0 * height;
        y -= h;
        char rect[256];
        std::snprintf(rect, sizeof rect,
                      "<rect class=\"bar-%s\" x=\"%d\" y=\"%.1f\" width=\"%d\" height=\"%.1f\" "
                      "fill=\"%s\"><title>%s %s %s: %.1f%%</title></rect>",
                      names[i], x, y, bar_w, h, parts[i].second, HtmlEscape(v).c_str(),
                      DensityLetter(b.density).c_str(), names[i], parts[i].first);
        body << rect;
      }
      body << "<text x=\"" << x + bar_w / 2 << "\" y=\"" << top + height + 12
           << "\" font-size=\"10\" text-anchor=\"middle\">" << DensityLetter(b.density)
           << "</text>";
      x += bar_w + gap;
    }
    body << "<text x=\"" << (group_x + x - gap) / 2 << "\" y=\"" << top + height + 26
         << "\" font-size=\"11\" text-anchor=\"middle\">" << HtmlEscape(v) << "</text>";
    x += group_gap;
  }
  const int width = std::max(x + 10, 240);
  std::ostringstream svg;
  svg << "<svg class=\"stacked-bars\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width
      << "\" height=\"" << top + height + 34 << "\" role=\"img\">";
  svg << "<text x=\"" << left << "\" y=\"14\" font-size=\"12\">" << HtmlEscape(title) << "</text>";
  for (int pct = 0; pct <= 100; pct += 50) {
    const double y = top + height - pct / 100.0 * height;
    svg << "<line x1=\"" << left - 4 << "\" x2=\"" << width - 6 << "\" y1=\"" << y << "\" y2=\""
        << y << "\" stroke=\"#ddd\"/><text x=\"" << left - 6 << "\" y=\"" << y + 3
        << "\" font-size=\"9\" text-anchor=\"end\">" << pct << "</text>";
  }
  svg << body.str() << "</svg>";
  return svg.str();
}

// Loss curves of one kind in one chart: one polyline per curve, named by `name_of` (its seed,
// or its variant).
std::string LossCurvesSvg(const std::vector<const Curve*>& curves, const std::string& title,
                          const std::function<std::string(const Curve&)>& name_of) {
  const int width = 360, height = 160, left = 44, top = 22, right = 10, bottom = 22;
  int64_t max_step = 1;
  double lo = 1e300, hi = -1e300;
  for (const auto* c : curves) {
    for (const auto& [step, loss] : c->points) {
      max_step = std::max(max_step, step);
      lo = std::min(lo, loss);
      hi = std::max(hi, loss);
    }
  }
  if (hi <= lo) hi = lo + 1;
  const char* palette[] = {"#1565c0", "#ef6c00", "#6a1b9a", "#00838f", "#ad1457", "#558b2f"};
  std::ostringstream svg;
  svg << "<svg class=\"loss-curves\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << width
      << "\" height=\"" << height << "\" role=\"img\"><text x=\"" << left
      << "\" y=\"14\" font-size=\"12\">" << HtmlEscape(title) << "</text>";
  char label[64];
  std::snprintf(label, sizeof label, "%.3g", hi);
  svg << "<text x=\"" << left - 4 << "\" y=\"" << top + 4
      << "\" font-size=\"9\" text-anchor=\"end\">" << label << "</text>";
  std::snprintf(label, sizeof label, "%.3g", lo);
  svg << "<text x=\"" << left - 4 << "\" y=\"" << height - bottom
      << "\" font-size=\"9\" text-anchor=\"end\">" << label << "</text>";
  svg << "<text x=\"" << width - right << "\" y=\"" << height - 6
      << "\" font-size=\"9\" text-anchor=\"end\">step " << max_step << "</text>";
  int i = 0;
  for (const auto* c : curves) {
    svg << "<polyline fill=\"none\" stroke-width=\"1.5\" stroke=\"" << palette[i++ % 6]
        << "\" points=\"";
    for (const auto& [step, loss] : c->points) {
      const double x = left + (width - left - right) * static_cast<double>(step) / max_step;
      const double y = top + (height - top - bottom) * (hi - loss) / (hi - lo);
      std::snprintf(label, sizeof label, "%.1f,%.1f ", x, y);
      svg << label;
    }
    svg << "\"><title>" << HtmlEscape(name_of(*c)) << "</title></polyline>";
  }
  svg << "</svg>";
  return svg.str();
}

constexpr const char* kPageCss = R"css(
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table.vabs { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 13px; }
table.vabs th, table.vabs td { border: 1px solid #ccc; padding: 2px 8px; }
table.vabs td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.vabs th { background: #f3f3f3; }
p.note { font-size: 12px; color: #555; margin-top: -1em; }
.charts { display: flex; flex-wrap: wrap; gap: 1em; }
.legend span { display: inline-block; width: 10px; height: 10px; margin: 0 4px 0 12px; }
)css";

}  // namespace

const char* ReportCss() { return kPageCss; }

std::string FormatRate(double value) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", value);
  std::string s = buf;
  while (!s.empty() && s.back() == '0') s.pop_back();
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s == "-0" ? "0" : s;
}

std::string Fixed2(double value) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", value);
  return std::string(buf) == "-0.00" ? "0.00" : buf;
}

Result<std::unique_ptr<Db>> OpenStudyForReading(const std::string& path) {
  OpenOptions options;
  options.read_only = true;
  VABS_ASSIGN_OR_RETURN(std::unique_ptr<Db> db, Db::Open(path, options));
  VABS_ASSIGN_OR_RETURN(int version, SchemaVersion(*db));
  if (version == 0) {
    return Status::FailedPrecondition(path +
                                      ": not a vabs study file (no schema_version "
                                      "table); check the path");
  }
  if (version < kSchemaVersion) {
    return Status::FailedPrecondition(
        path + ": schema version " + std::to_string(version) + " is older than this vabs (" +
        std::to_string(kSchemaVersion) + "); upgrade it with `vabs report --upgrade " + path +
        "` (with no coordinator running on it)");
  }
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(*db));
  // The views group and sort whole tables: keep their temporaries in memory, not temp files.
  VABS_RETURN_IF_ERROR(db->Exec("PRAGMA temp_store=MEMORY; PRAGMA cache_size=-65536;"));
  return db;
}

Result<Report> BuildReport(Db& db) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(db));  // idempotent
  Report report;
  {
    VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT name FROM studies ORDER BY id"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      if (!report.study.empty()) report.study += ", ";
      report.study += st.ColumnText(0);
    }
  }
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants, VariantOrder(db));
  VABS_ASSIGN_OR_RETURN(std::vector<StatsRow> stats, ReadSeedStats(db));
  VABS_ASSIGN_OR_RETURN(Table table1, BuildTableI(db));
  report.tables.push_back(std::move(table1));
  VABS_ASSIGN_OR_RETURN(std::vector<Table> table2, BuildTableII(db, variants, stats));
  for (auto& t : table2) report.tables.push_back(std::move(t));
  // Every variant against the study's first (the paper's baseline row).
  VABS_ASSIGN_OR_RETURN(auto seed_values, ReadSeedValues(db));
  for (size_t i = 1; i < variants.size(); ++i) {
    report.tables.push_back(ComparisonTable(variants[i], variants[0], seed_values));
  }
  VABS_ASSIGN_OR_RETURN(std::optional<Table> decisions, BuildSeedDecisions(db));
  if (decisions) report.tables.push_back(std::move(*decisions));
  VABS_ASSIGN_OR_RETURN(Table table3, BuildTableIII(db, variants));
  report.tables.push_back(std::move(table3));
  report.tables.push_back(BuildBreakdown(variants, stats, &report.bars));
  VABS_ASSIGN_OR_RETURN(Table perception, BuildPerception(db, variants));
  report.tables.push_back(std::move(perception));
  VABS_ASSIGN_OR_RETURN(std::optional<Table> schedule, BuildSchedule(db));
  if (schedule) report.tables.push_back(std::move(*schedule));
  VABS_ASSIGN_OR_RETURN(report.curves, ReadCurves(db));
  return report;
}

Result<Report> BuildComparisonReport(Db& db, const std::string& a, const std::string& b) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(db));
  Report report;
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants, VariantOrder(db));
  for (const std::string* v : {&a, &b}) {
    if (std::find(variants.begin(), variants.end(), *v) != variants.end()) continue;
    std::string known;
    for (const auto& name : variants) known += (known.empty() ? "" : ", ") + name;
    return Status::NotFound("--compare: variant \"" + *v + "\" is not in " + db.path() +
                            (known.empty() ? std::string("; it has no variants yet")
                                           : "; its variants are: " + known));
  }
  if (a == b) {
    return Status::InvalidArgument("--compare " + a + " " + b +
                                   ": name two different variants");
  }
  {
    VABS_ASSIGN_OR_RETURN(Statement st, db.Prepare("SELECT name FROM studies ORDER BY id"));
    while (true) {
      VABS_ASSIGN_OR_RETURN(bool row, st.Step());
      if (!row) break;
      if (!report.study.empty()) report.study += ", ";
      report.study += st.ColumnText(0);
    }
  }
  VABS_ASSIGN_OR_RETURN(auto seed_values, ReadSeedValues(db));
  report.tables.push_back(ComparisonTable(a, b, seed_values));
  return report;
}

Result<Report> BuildFilesComparisonReport(Db& a, Db& b, const std::string& label_a,
                                          const std::string& label_b) {
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(a));
  VABS_RETURN_IF_ERROR(RegisterStatisticsFunctions(b));
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants_a, VariantOrder(a));
  VABS_ASSIGN_OR_RETURN(std::vector<std::string> variants_b, VariantOrder(b));
  VABS_ASSIGN_OR_RETURN(auto values_a, ReadSeedValues(a));
  VABS_ASSIGN_OR_RETURN(auto values_b, ReadSeedValues(b));
  Report report;
  report.study = label_a + " against " + label_b;
  for (const std::string& v : variants_a) {
    if (std::find(variants_b.begin(), variants_b.end(), v) == variants_b.end()) continue;
    // The same variant name in two files: one side each, named by its file.
    const std::string name_a = v + " (" + label_a + ")", name_b = v + " (" + label_b + ")";
    std::map<std::string, SeedValues> both = {{name_a, values_a[v]}, {name_b, values_b[v]}};
    report.tables.push_back(ComparisonTable(name_a, name_b, both));
  }
  if (report.tables.empty()) {
    std::string names_a, names_b;
    for (const auto& v : variants_a) names_a += (names_a.empty() ? "" : ", ") + v;
    for (const auto& v : variants_b) names_b += (names_b.empty() ? "" : ", ") + v;
    return Status::NotFound("no variant is in both " + label_a + " (" + names_a + ") and " +
                            label_b + " (" + names_b + "); compare files of studies that share "
                            "variant names");
  }
  return report;
}

std::string RenderMarkdown(const Report& report) {
  std::ostringstream out;
  out << "# Study " << (report.study.empty() ? "(unnamed)" : report.study) << "\n";
  for (const auto& t : report.tables) {
    out << "\n## " << t.title << "\n\n";
    std::vector<size_t> width(t.headers.size(), 3);
    for (size_t c = 0; c < t.headers.size(); ++c) {
      width[c] = std::max(width[c], Utf8Width(t.headers[c]));
    }
    for (const auto& row : t.rows) {
      for (size_t c = 0; c < row.size() && c < width.size(); ++c) {
        width[c] = std::max(width[c], Utf8Width(row[c]));
      }
    }
    auto line = [&](const std::vector<std::string>& cells, bool header) {
      out << "|";
      for (size_t c = 0; c < width.size(); ++c) {
        const std::string cell = c < cells.size() ? cells[c] : "";
        const std::string pad(width[c] - Utf8Width(cell), ' ');
        // Numbers right-aligned, text left-aligned.
        out << " " << (!header && LooksNumeric(cell) ? pad + cell : cell + pad) << " |";
      }
      out << "\n";
    };
    line(t.headers, true);
    out << "|";
    for (size_t c = 0; c < width.size(); ++c) out << std::string(width[c] + 2, '-') << "|";
    out << "\n";
    for (const auto& row : t.rows) line(row, false);
    if (t.rows.empty()) out << "\n(no rows yet)\n";
    if (!t.note.empty()) out << "\n" << t.note << "\n";
  }
  return out.str();
}

std::string RenderLatex(const Report& report) {
  std::ostringstream out;
  out << "% vabs report: study " << report.study << "\n";
  for (const auto& t : report.tables) {
    out << "\n\\begin{table}[t]\n\\centering\n\\caption{" << LatexEscape(t.title) << "}\n";
    out << "\\begin{tabular}{l" << std::string(t.headers.size() - 1, 'c') << "}\n";
    for (size_t c = 0; c < t.headers.size(); ++c) {
      out << (c ? " & " : "") << "\\textbf{" << LatexEscape(t.headers[c]) << "}";
    }
    out << " \\\\\n\\hline\n";
    for (const auto& row : t.rows) {
      for (size_t c = 0; c < row.size(); ++c) out << (c ? " & " : "") << LatexEscape(row[c]);
      out << " \\\\\n";
    }
    out << "\\end{tabular}\n\\end{table}\n";
  }
  return out.str();
}

std::string RenderCsv(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    out << "# " << t.title << "\n";
    out << CsvField("table");
    for (const auto& h : t.headers) out << "," << CsvField(h);
    out << "\n";
    for (const auto& row : t.rows) {
      out << t.id;
      for (const auto& cell : row) out << "," << CsvField(cell);
      out << "\n";
    }
    out << "\n";
  }
  return out.str();
}

std::string RenderJsonLines(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    for (const auto& r : t.records) {
      json line = {{"table", t.id}};
      line.update(r);
      out << line.dump() << "\n";
    }
  }
  return out.str();
}

std::string RenderHtmlFragment(const Report& report) {
  std::ostringstream out;
  for (const auto& t : report.tables) {
    out << "<h2>" << HtmlEscape(t.title) << "</h2>\n<table class=\"vabs\" data-table=\"" << t.id
        << "\"><thead><tr>";
    for (const auto& h : t.headers) out << "<th>" << HtmlEscape(h) << "</th>";
    out << "</tr></thead><tbody>";
    for (const auto& row : t.rows) {
      out << "<tr>";
      for (const auto& cell : row) {
        out << (LooksNumeric(cell) ? "<td class=\"num\">" : "<td>") << HtmlEscape(cell) << "</td>";
      }
      out << "</tr>";
    }
    if (t.rows.empty()) {
      out << "<tr><td colspan=\"" << t.headers.size() << "\">no rows yet</td></tr>";
    }
    out << "</tbody></table>\n";
    if (!t.note.empty()) out << "<p class=\"note\">" << HtmlEscape(t.note) << "</p>\n";
  }
  // Stacked bars: one chart per (town, weather split).
  out << "<h2>Success / collision / timeout</h2>\n<div class=\"legend\"><span style=\"background:"
      << kSuccessColour << "\"></span>success<span style=\"background:" << kCollisionColour
      << "\"></span>collision<span style=\"background:" << kTimeoutColour
      << "\"></span>timeout</div>\n<div class=\"charts\" id=\"bars\">";
  std::map<std::pair<std::string, std::string>, std::vector<Bar>> groups;
  for (const auto& b : report.bars) groups[{b.town, b.weather_split}].push_back(b);
  for (const auto& [key, bars] : groups) {
    out << StackedBarsSvg(bars, key.first + ", " + SplitLabel(key.second));
  }
  if (groups.empty()) out << "<p>no episodes yet</p>";
  out << "</div>\n<h2>Training loss</h2>\n<div class=\"charts\" id=\"curves\">";
  // One chart per kind of curve: a perception net's loss (another net, another scale) would
  // flatten the policies' curves beside it.
  std::map<std::string, std::vector<const Curve*>> policy_by_variant;
  std::vector<const Curve*> perception;
  for (const auto& c : report.curves) {
    if (c.stage == "train_perception") {
      perception.push_back(&c);
    } else {
      policy_by_variant[c.variant].push_back(&c);
    }
  }
  for (const auto& [variant, curves] : policy_by_variant) {
    out << LossCurvesSvg(curves, variant + ": policy loss per seed", [](const Curve& c) {
      return "seed " + std::to_string(c.training_seed);
    });
  }
  if (!perception.empty()) {
    out << LossCurvesSvg(perception, "perception loss per variant",
                         [](const Curve& c) { return c.variant; });
  }
  if (report.curves.empty()) out << "<p>no training curves yet</p>";
  out << "</div>\n";
  return out.str();
}

std::string RenderHtmlPage(const Report& report) {
  std::ostringstream out;
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>vabs: "
      << HtmlEscape(report.study) << "</title><style>" << kPageCss << "</style></head><body>\n"
      << "<h1>Study " << HtmlEscape(report.study) << "</h1>\n"
      << RenderHtmlFragment(report) << "</body></html>\n";
  return out.str();
}

}  // namespace vabs::results
