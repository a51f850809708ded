// The report's tables (results/report_tables.h): each read from the statistics views of a study
// file and formatted into cells and typed records.
#include "results/report_tables.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <set>
#include <tuple>

#include "results/schedule.h"
#include "results/statistics.h"
#include "shared/proto/study.pb.h"
#include "shared/textproto.h"

namespace vabs::results {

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

std::string SeedsCell(int finished, int planned, int failed) {
  std::string s = std::to_string(finished) + "/" + std::to_string(planned) + " seeds";
  if (failed > 0) s += " (" + std::to_string(failed) + " failed)";
  return s;
}

std::string SplitLabel(const std::string& split) {
  return split.empty() ? "all weathers" : split + " weather";
}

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
                 " 100.0 * sum(hit_while_stopped != 0 AND outcome LIKE 'collision%')"
                 " / count(*) AS r"
                 " FROM episodes GROUP BY 1, 2, 3, 4, 5, 6),"
                 " seeds AS (SELECT variant, training_seed, town, weather_split, density,"
                 " avg(r) AS r"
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

namespace {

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

}  // namespace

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
    std::vector<std::string> r = {std::get<1>(key),
                                  std::get<2>(key).empty() ? "-" : std::get<2>(key)};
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

}  // namespace vabs::results
