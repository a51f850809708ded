// The pieces of the report (results/report.h): the queries that build each table, the
// comparison of two variants' seeds, and the cell formats and escapes the renderers share.
// Internal to results/: report.cc, report_tables.cc, report_table2.cc, report_comparison.cc,
// report_text.cc and report_html.cc.
#pragma once

#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "results/db.h"
#include "results/report.h"
#include "shared/status.h"

namespace vabs::results {

// ---- cell formats (report_tables.cc) ----

// The column's value, or nullopt for NULL.
std::optional<double> OptDouble(const Statement& st, int col);
// The value as a JSON number, or null.
nlohmann::json OptJson(const std::optional<double>& v);
// Fixed2 of the value, or "-".
std::string OptFixed2(const std::optional<double>& v);
// The paper's task letter of a density: E, R, D, O (overall); anything else as it is.
std::string DensityLetter(const std::string& density);
// Sort rank of a density: empty, regular, dense, overall, then the rest.
int DensityOrder(const std::string& density);
// "3/5 seeds", with " (1 failed)" when seeds failed.
std::string SeedsCell(int finished, int planned, int failed);
// "test weather", "train weather"; "all weathers" for no split.
std::string SplitLabel(const std::string& split);

// The study names of the file in id order, comma separated ("" for none) (report.cc).
Result<std::string> StudyNames(Db& db);

// ---- the tables (report_tables.cc) ----

// Variants in study order: the annotation_cost rows (written at registration), then jobs,
// then episodes, so a table lists them as the spec does.
Result<std::vector<std::string>> VariantOrder(Db& db);

// One row of seed_stats: a (variant, town, weather split, density) cell over training seeds.
struct StatsRow {
  std::string variant, town, split, density;
  int seeds = 0, planned = 0, failed = 0;
  double mean = 0;
  std::optional<double> std, cv, ci95;
  double collision = 0, timeout = 0, vehicle = 0, pedestrian = 0, static_ = 0;
  double hit_while_stopped = 0;  // collisions while the ego stood still, % of episodes
};
// The cells with at least one finished seed, with their hit-while-stopped rate.
Result<std::vector<StatsRow>> ReadSeedStats(Db& db);

// Table I from the annotation_cost rows, or computed from the registered spec if the
// coordinator has not written them.
Result<Table> BuildTableI(Db& db);
// Table II (report_table2.cc): one block per (variant, town, weather split), rows E / R / D / O.
Result<std::vector<Table>> BuildTableII(Db& db, const std::vector<std::string>& variants,
                                         const std::vector<StatsRow>& stats);
// Table III: per variant, its best model (highest mean success) over evaluation repetitions.
Result<Table> BuildTableIII(Db& db, const std::vector<std::string>& variants);
// The success / collision / timeout breakdown (Figs. 3, 5, 6), mean over training seeds; one
// bar per row appended to `bars`.
Table BuildBreakdown(const std::vector<std::string>& variants, std::vector<StatsRow> stats,
                     std::vector<Bar>* bars);
// The perception models' metrics per variant and where they were measured.
Result<Table> BuildPerception(Db& db, const std::vector<std::string>& variants);
// Adaptive seeds: each training seed the coordinator added, and why; none without any.
Result<std::optional<Table>> BuildSeedDecisions(Db& db);
// Makespan against its lower bound, one row per finished study; none before one finished.
Result<std::optional<Table>> BuildSchedule(Db& db);
// The training-loss curves, at most ~200 points each.
Result<std::vector<Curve>> ReadCurves(Db& db);

// ---- comparisons (report_comparison.cc) ----

// Per-seed success of one variant's cells, O rows included:
// (town, split, density) -> training seed -> rate.
using SeedValues = std::map<std::tuple<std::string, std::string, std::string>,
                            std::map<int64_t, double>>;
// SeedValues of every variant of the file.
Result<std::map<std::string, SeedValues>> ReadSeedValues(Db& db);
// The comparison of variant `a` against `b`, one row per cell that either has seeds in.
Table ComparisonTable(const std::string& a, const std::string& b,
                      const std::map<std::string, SeedValues>& values);

// ---- shared by the renderers (report_text.cc) ----

// `s` with each character of `specials` replaced by the string at its position.
std::string Escape(const std::string& s, const std::string& specials,
                   const std::vector<std::string>& replacements);
// A cell to right-align: it starts with a digit or "±".
bool LooksNumeric(const std::string& s);

}  // namespace vabs::results
