// The study's tables, read from the statistics views of a study file (docs/design.md): Table I
// (annotation cost), Table II (success per training seed with mean / std / CV / 95 % CI and
// planned vs finished seeds), Table III (mean +- std over evaluation repetitions), the success /
// collision / timeout breakdown behind Figs. 3, 5, 6, the perception models' metrics and the
// training-loss curves; rendered as Markdown, LaTeX, CSV, JSON lines or HTML (tables + inline
// SVG charts).
#pragma once

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "results/db.h"
#include "shared/status.h"

namespace vabs::results {

// A table ready to print: cells are formatted text; `records` holds the same rows with typed
// values (numbers as numbers, missing as null) for --json and the dashboard.
struct Table {
  std::string id;  // table1 | table2 | comparison | table3 | breakdown | perception
  std::string title;
  std::vector<std::string> headers;
  std::vector<std::vector<std::string>> rows;
  std::vector<nlohmann::json> records;
  std::string note;  // a footnote, may be empty
};

// One stacked bar (Figs. 3, 5, 6): mean percentages over the finished training seeds.
struct Bar {
  std::string variant, town, weather_split, density;
  double success = 0, collision = 0, timeout = 0;
  int seeds = 0;
};

// A training-loss curve of one trained model: a policy (stage "train_policy", one per
// training seed) or a variant's perception net (stage "train_perception").
struct Curve {
  std::string variant;
  int64_t training_seed = 0;
  std::string stage = "train_policy";
  std::vector<std::pair<int64_t, double>> points;  // (step, loss), at most ~200
};

struct Report {
  std::string study;  // the study names of the file, comma separated
  std::vector<Table> tables;
  std::vector<Bar> bars;
  std::vector<Curve> curves;
};

// Opens a study file for reading: read-only, schema checked, statistics functions registered.
// A file older than this binary is refused (FailedPrecondition) with the command that
// upgrades it; a newer one is refused by Db::Open.
Result<std::unique_ptr<Db>> OpenStudyForReading(const std::string& path);

// Reads every table from `db` (registering the statistics functions on it). Works on a study
// in progress (cells fill in as rows arrive) and on an empty file (tables without rows).
Result<Report> BuildReport(Db& db);

// Only the comparison of variant `a` against `b` (the "Comparison" table of BuildReport):
// per (town, weather split, density) the difference of mean success across training seeds
// with Welch and bootstrap 95 % intervals, P(A > B) and the seeds per side needed
// (results/statistics.h). NotFound naming the study's variants if one is not in the file;
// InvalidArgument if a == b.
Result<Report> BuildComparisonReport(Db& db, const std::string& a, const std::string& b);
// Two study files side by side: for every variant name both hold, the comparison of its seeds
// in `a` against its seeds in `b` (labelled by `label_a` / `label_b`, e.g. the file names).
// NotFound when they share no variant.
Result<Report> BuildFilesComparisonReport(Db& a, Db& b, const std::string& label_a,
                                          const std::string& label_b);

std::string RenderMarkdown(const Report& report);
std::string RenderLatex(const Report& report);
std::string RenderCsv(const Report& report);
// One JSON object per table row: {"table": id, ...typed record...}.
std::string RenderJsonLines(const Report& report);
// The tables and charts as an HTML fragment (no <html>), for the page and the dashboard.
std::string RenderHtmlFragment(const Report& report);
// A self-contained page (inline CSS, no scripts, no external resources).
std::string RenderHtmlPage(const Report& report);
// The CSS of the tables and charts, shared by the page and the dashboard.
const char* ReportCss();

// Formats a percentage as the paper prints per-seed values: "26", "16.67".
std::string FormatRate(double value);
// Fixed two decimals: "41.20".
std::string Fixed2(double value);

}  // namespace vabs::results
