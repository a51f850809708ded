// The report of a study file with known rows: every number of the Markdown report, planned
// versus finished seeds, and the other formats.
#include "results/report.h"

#include <gtest/gtest.h>

#include <sstream>

#include "results/dashboard.h"
#include "results/statistics.h"
#include "study_fixture.h"

namespace vabs::results {
namespace {

using nlohmann::json;

Report FixtureReport(int cilrs_seeds = 5) {
  auto db = Db::Open(":memory:");
  VABS_CHECK(db.ok());
  VABS_CHECK(RegisterStatisticsFunctions(**db).ok());
  VABS_CHECK(testing::WriteFixtureStudy(**db, cilrs_seeds).ok());
  auto report = BuildReport(**db);
  VABS_CHECK(report.ok());
  return std::move(report).value();
}

// Every number below was checked against an independent computation (Python's statistics
// module over the fixture's outcome rule, study_fixture.h): per-seed rates, mean, std (n - 1),
// CV, 95 % t intervals, the O rows, Table III's repetition spread and the breakdown; the
// comparisons' Welch intervals, df, P(A > B) and seeds needed against mpmath's t quantiles,
// their bootstrap intervals against Python's random.choices bootstrap (within its noise).
const char* kGolden = R"golden(# Study fixture

## Table I: annotation cost per variant

| Variant | Kind     | Classes | Labeled images | s / image / class | Cost (hours) |
|---------|----------|---------|----------------|-------------------|--------------|
| cilrs   | rgb      |       0 |              0 |                 0 |          0.0 |
| hybrid  | hybrid   |       6 |           1600 |                20 |         53.3 |
| std6    | standard |       6 |           1600 |               300 |        800.0 |

Fine masks 300 s per image per class, boxes / coarse polygons 20 s (Zlateski et al.).

## Table II: cilrs - Town02, test weather - success rate (%) per training seed

| Task | Seed 1 | Seed 2 | Seed 3 | Seed 4 | Seed 5 | Mean  | Std  | CV   | 95% CI | Eval noise | Seeds     |
|------|--------|--------|--------|--------|--------|-------|------|------|--------|------------|-----------|
| E    |     26 |     44 |     42 |     48 |     46 | 41.20 | 8.79 | 0.21 | ±10.91 |       62 % | 5/5 seeds |
| R    |     24 |     26 |     30 |     32 |     40 | 30.40 | 6.23 | 0.20 |  ±7.73 |      110 % | 5/5 seeds |
| D    |      0 |      2 |      4 |      4 |     18 |  5.60 | 7.13 | 1.27 |  ±8.85 |       20 % | 5/5 seeds |
| O    |  16.67 |     24 |  25.33 |     28 |  34.67 | 25.73 | 6.53 | 0.25 |  ±8.10 |       26 % | 5/5 seeds |

Std is the sample standard deviation (n - 1) across training seeds, CV = std / mean, 95% CI the half-width of the t interval of the mean; O is the mean of the densities of each seed. Eval noise: the share of the variance across seeds that the evaluation alone would give, the seeds' mean binomial variance p (1 - p) / (n - 1) over their n episodes (O: that of a mean of the densities) against the seeds' variance; near or above 100 % the seeds differ by no more than their evaluation can tell.

## Table II: hybrid - Town02, test weather - success rate (%) per training seed

| Task | Seed 1 | Seed 2 | Seed 3 | Seed 4 | Seed 5 | Mean  | Std  | CV   | 95% CI | Eval noise | Seeds     |
|------|--------|--------|--------|--------|--------|-------|------|------|--------|------------|-----------|
| E    |     76 |     80 |     82 |     78 |     90 | 81.20 | 5.40 | 0.07 |  ±6.71 |      105 % | 5/5 seeds |
| R    |     64 |     68 |     72 |     72 |     72 | 69.60 | 3.58 | 0.05 |  ±4.44 |      336 % | 5/5 seeds |
| D    |     28 |     22 |     18 |     34 |     22 | 24.80 | 6.26 | 0.25 |  ±7.77 |       95 % | 5/5 seeds |
| O    |     56 |  56.67 |  57.33 |  61.33 |  61.33 | 58.53 | 2.60 | 0.04 |  ±3.23 |      183 % | 5/5 seeds |

Std is the sample standard deviation (n - 1) across training seeds, CV = std / mean, 95% CI the half-width of the t interval of the mean; O is the mean of the densities of each seed. Eval noise: the share of the variance across seeds that the evaluation alone would give, the seeds' mean binomial variance p (1 - p) / (n - 1) over their n episodes (O: that of a mean of the densities) against the seeds' variance; near or above 100 % the seeds differ by no more than their evaluation can tell.

## Table II: std6 - Town02, test weather - success rate (%) per training seed

| Task | Seed 1 | Seed 2 | Seed 3 | Mean  | Std  | CV   | 95% CI | Eval noise | Seeds                |
|------|--------|--------|--------|-------|------|------|--------|------------|----------------------|
| E    |     90 |     80 | failed | 85.00 | 7.07 | 0.08 | ±63.53 |       39 % | 2/3 seeds (1 failed) |
| R    |     74 |     60 | failed | 67.00 | 9.90 | 0.15 | ±88.94 |       32 % | 2/3 seeds (1 failed) |
| D    |     30 |     20 | failed | 25.00 | 7.07 | 0.28 | ±63.53 |       47 % | 2/3 seeds (1 failed) |
| O    |  64.67 |  53.33 | -      | 59.00 | 8.01 | 0.14 | ±72.00 |       13 % | 2/3 seeds (1 failed) |

Std is the sample standard deviation (n - 1) across training seeds, CV = std / mean, 95% CI the half-width of the t interval of the mean; O is the mean of the densities of each seed. Eval noise: the share of the variance across seeds that the evaluation alone would give, the seeds' mean binomial variance p (1 - p) / (n - 1) over their n episodes (O: that of a mean of the densities) against the seeds' variance; near or above 100 % the seeds differ by no more than their evaluation can tell.

## Comparison: hybrid - cilrs, difference of mean success rate (points)

| Town   | Weather      | Task | Mean hybrid | Mean cilrs | Diff  | Welch 95% CI   | Welch df | Bootstrap 95% CI | P(hybrid > cilrs) | Seeds | Seeds needed |
|--------|--------------|------|-------------|------------|-------|----------------|----------|------------------|-------------------|-------|--------------|
| Town02 | test weather | E    |       81.20 |      41.20 | 40.00 | [28.97, 51.03] |      6.6 | [32.80, 48.80]   |              1.00 | 5 / 5 |            2 |
| Town02 | test weather | R    |       69.60 |      30.40 | 39.20 | [31.45, 46.95] |      6.4 | [33.20, 44.40]   |              1.00 | 5 / 5 |            2 |
| Town02 | test weather | D    |       24.80 |       5.60 | 19.20 | [9.39, 29.01]  |      7.9 | [11.20, 26.40]   |              0.98 | 5 / 5 |            3 |
| Town02 | test weather | O    |       58.53 |      25.73 | 32.80 | [24.83, 40.77] |      5.2 | [27.33, 38.27]   |              1.00 | 5 / 5 |            3 |

Diff = mean(hybrid) - mean(cilrs) across training seeds. Welch: t interval with Welch-Satterthwaite df. Bootstrap: percentile interval of 10000 stratified resamples (each variant's seeds resampled with replacement; seeded, deterministic). P(A > B): share of all seed pairs where A beats B, ties 1/2. Seeds needed: smallest n per side with t(0.975, df(n)) * sqrt((sA^2 + sB^2) / n) < |Diff|, df(n) = (n - 1) (sA^2 + sB^2)^2 / (sA^4 + sB^4): the Welch interval would exclude 0 if the observed difference and spreads held (about 50 % power, not a power analysis).

## Comparison: std6 - cilrs, difference of mean success rate (points)

| Town   | Weather      | Task | Mean std6 | Mean cilrs | Diff  | Welch 95% CI    | Welch df | Bootstrap 95% CI | P(std6 > cilrs) | Seeds | Seeds needed |
|--------|--------------|------|-----------|------------|-------|-----------------|----------|------------------|-----------------|-------|--------------|
| Town02 | test weather | E    |     85.00 |      41.20 | 43.80 | [20.29, 67.31]  |      2.4 | [34.40, 53.60]   |            1.00 | 2 / 5 |            2 |
| Town02 | test weather | R    |     67.00 |      30.40 | 36.60 | [-17.57, 90.77] |      1.3 | [26.40, 46.80]   |            1.00 | 2 / 5 |            3 |
| Town02 | test weather | D    |     25.00 |       5.60 | 19.40 | [-7.45, 46.25]  |      1.9 | [10.80, 28.00]   |            1.00 | 2 / 5 |            3 |
| Town02 | test weather | O    |     59.00 |      25.73 | 33.27 | [-2.69, 69.22]  |      1.6 | [24.27, 42.53]   |            1.00 | 2 / 5 |            2 |

Diff = mean(std6) - mean(cilrs) across training seeds. Welch: t interval with Welch-Satterthwaite df. Bootstrap: percentile interval of 10000 stratified resamples (each variant's seeds resampled with replacement; seeded, deterministic). P(A > B): share of all seed pairs where A beats B, ties 1/2. Seeds needed: smallest n per side with t(0.975, df(n)) * sqrt((sA^2 + sB^2) / n) < |Diff|, df(n) = (n - 1) (sA^2 + sB^2)^2 / (sA^4 + sB^4): the Welch interval would exclude 0 if the observed difference and spreads held (about 50 % power, not a power analysis).

## Table III: success rate (%) over evaluation repetitions of one model, mean ± std

| Variant | Model  | Town   | Weather      | E            | R            | D            | Repetitions |
|---------|--------|--------|--------------|--------------|--------------|--------------|-------------|
| cilrs   | seed 5 | Town02 | test weather |        46.00 |        40.00 |        18.00 |           1 |
| hybrid  | seed 4 | Town02 | test weather |        78.00 |        72.00 |        34.00 |           1 |
| std6    | seed 1 | Town02 | test weather | 90.00 ± 4.00 | 74.00 ± 4.00 | 30.00 ± 4.00 |           3 |

Model: the variant's training seed with the highest mean success (the paper's best model); this spread is evaluation noise only, not training-seed variance.

## Success / collision / timeout (%), mean over training seeds (Figs. 3, 5, 6)

| Variant | Town   | Weather      | Task | Success | Collision | Timeout | Vehicle | Pedestrian | Static | Hit stopped | Seeds                |
|---------|--------|--------------|------|---------|-----------|---------|---------|------------|--------|-------------|----------------------|
| cilrs   | Town02 | test weather | E    |   41.20 |     42.80 |   16.00 |   28.80 |       0.00 |  14.00 |        0.80 |            5/5 seeds |
| cilrs   | Town02 | test weather | R    |   30.40 |     50.80 |   18.80 |   34.40 |       0.00 |  16.40 |        0.80 |            5/5 seeds |
| cilrs   | Town02 | test weather | D    |    5.60 |     70.00 |   24.40 |   46.80 |       0.00 |  23.20 |        0.80 |            5/5 seeds |
| cilrs   | Town02 | test weather | O    |   25.73 |     54.53 |   19.73 |   36.67 |       0.00 |  17.87 |        0.80 |            5/5 seeds |
| hybrid  | Town02 | test weather | E    |   81.20 |     12.80 |    6.00 |    8.80 |       0.00 |   4.00 |        0.80 |            5/5 seeds |
| hybrid  | Town02 | test weather | R    |   69.60 |     22.00 |    8.40 |   15.20 |       0.00 |   6.80 |        0.80 |            5/5 seeds |
| hybrid  | Town02 | test weather | D    |   24.80 |     54.80 |   20.40 |   36.80 |       0.00 |  18.00 |        0.80 |            5/5 seeds |
| hybrid  | Town02 | test weather | O    |   58.53 |     29.87 |   11.60 |   20.27 |       0.00 |   9.60 |        0.80 |            5/5 seeds |
| std6    | Town02 | test weather | E    |   85.00 |      9.67 |    5.33 |    7.00 |       0.00 |   2.67 |        1.00 | 2/3 seeds (1 failed) |
| std6    | Town02 | test weather | R    |   67.00 |     23.67 |    9.33 |   16.00 |       0.00 |   7.67 |        1.00 | 2/3 seeds (1 failed) |
| std6    | Town02 | test weather | D    |   25.00 |     55.33 |   19.67 |   37.00 |       0.00 |  18.33 |        1.00 | 2/3 seeds (1 failed) |
| std6    | Town02 | test weather | O    |   59.00 |     29.56 |   11.44 |   20.00 |       0.00 |   9.56 |        1.00 | 2/3 seeds (1 failed) |

## Perception: IoU per class and detector AP per variant, where measured

| Variant | Measured on           | mIoU          | lane_marking  | vehicle | AP50 vehicle | Seeds |
|---------|-----------------------|---------------|---------------|---------|--------------|-------|
| hybrid  | control               |               |               |   0.610 |              |     1 |
| hybrid  | town02_test           |         0.800 |               |         |        0.550 |     1 |
| std6    | town02_test           | 0.700 ± 0.028 | 0.350 ± 0.071 |         |              |     2 |
| std6    | town02_test/weather14 |               |         0.100 |         |              |     1 |

town02_test: held-out Town02 frames in the test weathers; town01_train: held-out Town01 frames in the train weathers (never training images); control: the abstraction of the policy's own training frames. Mean over perception seeds (± std).
)golden";

TEST(Report, MarkdownGolden) {
  const std::string md = RenderMarkdown(FixtureReport());
  if (md != kGolden) {
    // Line by line, so a failure names the number that changed.
    std::istringstream got(md), want(kGolden);
    std::string g, w;
    int line = 0;
    while (std::getline(want, w)) {
      ++line;
      std::getline(got, g);
      EXPECT_EQ(g, w) << "report line " << line;
    }
    ADD_FAILURE() << "full report:\n" << md;
  }
}

TEST(Report, AStudyInProgressSaysWhichSeedsAreMissing) {
  const std::string md = RenderMarkdown(FixtureReport(/*cilrs_seeds=*/3));
  // CILRS: 3 of 5 seeds evaluated; its std is over 3 seeds and says so.
  EXPECT_NE(md.find("| E    |     26 |     44 |     42 | -      | -      | 37.33 | 9.87 | 0.26 "),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("3/5 seeds"), std::string::npos);
  // Hybrid: planned, nothing finished yet.
  EXPECT_NE(md.find("0/5 seeds"), std::string::npos);
}

TEST(Report, JsonLinesAreTypedRecords) {
  std::istringstream lines(RenderJsonLines(FixtureReport()));
  std::string line;
  int table2 = 0;
  bool saw_std6_overall = false;
  while (std::getline(lines, line)) {
    const json j = json::parse(line);  // throws (fails the test) on a bad line
    ASSERT_TRUE(j.contains("table"));
    if (j["table"] != "table2") continue;
    ++table2;
    if (j["variant"] == "cilrs" && j["density"] == "dense") {
      EXPECT_NEAR(j["mean"].get<double>(), 5.6, 1e-9);
      EXPECT_NEAR(j["cv"].get<double>(), 1.2727521, 1e-6);
      EXPECT_EQ(j["per_seed"]["5"], 18.0);
    }
    if (j["variant"] == "std6" && j["density"] == "overall") {
      saw_std6_overall = true;
      EXPECT_EQ(j["seeds"], 2);
      EXPECT_EQ(j["planned_seeds"], 3);
      EXPECT_EQ(j["failed_seeds"], 1);
      EXPECT_TRUE(j["per_seed"]["3"].is_null());
    }
  }
  EXPECT_EQ(table2, 12);  // 3 variants x E/R/D/O
  EXPECT_TRUE(saw_std6_overall);
}

TEST(Report, CsvLatexAndHtml) {
  const Report report = FixtureReport();
  const std::string csv = RenderCsv(report);
  EXPECT_NE(csv.find("table2,E,26,44,42,48,46,41.20,8.79,0.21,±10.91,62 %,5/5 seeds"), std::string::npos)
      << csv;
  const std::string latex = RenderLatex(report);
  EXPECT_NE(latex.find("E & 26 & 44 & 42 & 48 & 46 & 41.20 & 8.79 & 0.21 & $\\pm$10.91"),
            std::string::npos)
      << latex;
  EXPECT_EQ(latex.find("±"), std::string::npos);
  const std::string html = RenderHtmlPage(report);
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("<td class=\"num\">41.20</td>"), std::string::npos);
  EXPECT_NE(html.find("<svg class=\"stacked-bars\""), std::string::npos);
  EXPECT_NE(html.find("<svg class=\"loss-curves\""), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);  // the static page needs no script
  // And loads nothing (the only URL is the SVG namespace name).
  EXPECT_EQ(html.find("src="), std::string::npos);
  EXPECT_EQ(html.find("href="), std::string::npos);
  EXPECT_EQ(html.find("@import"), std::string::npos);
}

TEST(Report, PerceptionCurvesHaveTheirOwnChart) {
  // A perception net's curve (stored under training seed 0) is another kind of curve: it is
  // not drawn among the policies' seeds.
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  ASSERT_TRUE(RegisterStatisticsFunctions(**db).ok());
  ASSERT_TRUE(testing::WriteFixtureStudy(**db).ok());
  ASSERT_TRUE((*db)->Exec("INSERT INTO jobs(key, kind, kind_version, seed, spec, state, attempts,"
                          " created_at, stage, variant) VALUES ('tp/hybrid', 'train_perception',"
                          " 1, 9, x'', 'done', 1, '2026-01-01T00:00:00Z', 'train_perception',"
                          " 'hybrid');"
                          "INSERT INTO training_curves(job_key, variant, training_seed, step, loss)"
                          " VALUES ('tp/hybrid', 'hybrid', 0, 0, 5.09), ('tp/hybrid', 'hybrid', 0,"
                          " 600, 1.2);")
                  .ok());
  auto report = BuildReport(**db);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const std::string html = RenderHtmlFragment(*report);
  const size_t policy = html.find("hybrid: policy loss per seed");
  const size_t perception = html.find("perception loss per variant");
  ASSERT_NE(policy, std::string::npos) << html;
  ASSERT_NE(perception, std::string::npos) << html;
  const std::string policy_chart = html.substr(policy, html.find("</svg>", policy) - policy);
  EXPECT_EQ(policy_chart.find("<title>seed 0</title>"), std::string::npos) << policy_chart;
  EXPECT_NE(policy_chart.find("<title>seed 5</title>"), std::string::npos) << policy_chart;
  const std::string perception_chart =
      html.substr(perception, html.find("</svg>", perception) - perception);
  EXPECT_NE(perception_chart.find("<title>hybrid</title>"), std::string::npos);
  EXPECT_EQ(perception_chart.find("<title>seed"), std::string::npos);
  // The dashboard's JSON says which kind each curve is.
  int perception_curves = 0;
  const json report_json = ReportJson(*report);
  for (const auto& c : report_json["curves"]) {
    perception_curves += c["stage"] == "train_perception";
  }
  EXPECT_EQ(perception_curves, 1);
}

TEST(Report, CompareTwoVariants) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  ASSERT_TRUE(testing::WriteFixtureStudy(**db).ok());
  auto report = BuildComparisonReport(**db, "hybrid", "cilrs");
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  ASSERT_EQ(report->tables.size(), 1u);
  const Table& t = report->tables[0];
  EXPECT_EQ(t.id, "comparison");
  ASSERT_EQ(t.records.size(), 4u);  // E, R, D, O
  const json& dense = t.records[2];
  EXPECT_EQ(dense["density"], "dense");
  EXPECT_NEAR(dense["diff"].get<double>(), 19.2, 1e-9);
  // Welch by hand (mpmath's t): df 7.8693, 19.2 +- 9.8119.
  EXPECT_NEAR(dense["welch"]["df"].get<double>(), 7.869272918, 1e-6);
  EXPECT_NEAR(dense["welch"]["lo"].get<double>(), 9.388090578, 1e-6);
  EXPECT_NEAR(dense["welch"]["hi"].get<double>(), 29.011909422, 1e-6);
  // 24 of 25 pairs won, one tie (18 vs 18): (24 + 0.5) / 25.
  EXPECT_NEAR(dense["p_improvement"].get<double>(), 0.98, 1e-12);
  EXPECT_EQ(dense["seeds_needed_per_side"], 3);
  EXPECT_EQ(dense["bootstrap"]["resamples"], kBootstrapResamples);
  // The reverse comparison mirrors it.
  auto reverse = BuildComparisonReport(**db, "cilrs", "hybrid");
  ASSERT_TRUE(reverse.ok());
  const json& back = reverse->tables[0].records[2];
  EXPECT_NEAR(back["diff"].get<double>(), -19.2, 1e-9);
  EXPECT_NEAR(back["p_improvement"].get<double>(), 0.02, 1e-12);
  EXPECT_NEAR(back["welch"]["lo"].get<double>(), -29.011909422, 1e-6);
  // Formats: CSV and LaTeX carry the same row.
  EXPECT_NE(RenderCsv(*report).find("comparison,Town02,test weather,D,24.80,5.60,19.20,"
                                    "\"[9.39, 29.01]\",7.9"),
            std::string::npos)
      << RenderCsv(*report);
  EXPECT_NE(RenderLatex(*report).find("D & 24.80 & 5.60 & 19.20 & [9.39, 29.01] & 7.9"),
            std::string::npos);
}

// Two study files: every variant both hold, this file's seeds against the other's. The full
// fixture against one with only 3 CILRS seeds: only cilrs is shared with seeds on both sides.
TEST(Report, CompareTwoFiles) {
  auto full = Db::Open(":memory:"), part = Db::Open(":memory:");
  ASSERT_TRUE(full.ok() && part.ok());
  ASSERT_TRUE(testing::WriteFixtureStudy(**full).ok());
  ASSERT_TRUE(testing::WriteFixtureStudy(**part, 3).ok());
  auto report = BuildFilesComparisonReport(**full, **part, "a.db", "b.db");
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  bool cilrs = false;
  for (const Table& t : report->tables) {
    EXPECT_EQ(t.id, "comparison");
    if (t.title.find("cilrs (a.db) - cilrs (b.db)") == std::string::npos) continue;
    cilrs = true;
    ASSERT_FALSE(t.records.empty());
    const json& empty = t.records[0];
    EXPECT_EQ(empty["density"], "empty");
    // CILRS E seeds 26, 44, 42, 48, 46 (mean 41.2) against the first three (mean 37.33).
    EXPECT_NEAR(empty["diff"].get<double>(), 41.2 - (26.0 + 44 + 42) / 3, 1e-9);
  }
  EXPECT_TRUE(cilrs) << RenderMarkdown(*report);
  // A file against itself: every difference is 0.
  auto same = BuildFilesComparisonReport(**full, **full, "a.db", "a.db");
  ASSERT_TRUE(same.ok());
  for (const Table& t : same->tables) {
    for (const json& r : t.records) {
      if (!r["diff"].is_null()) EXPECT_NEAR(r["diff"].get<double>(), 0.0, 1e-9) << t.title;
    }
  }
}

TEST(Report, CompareNamesTheVariantsOnAMistake) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  ASSERT_TRUE(testing::WriteFixtureStudy(**db).ok());
  auto missing = BuildComparisonReport(**db, "hybird", "cilrs");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("\"hybird\""), std::string::npos);
  EXPECT_NE(missing.status().message().find("cilrs, hybrid, std6"), std::string::npos)
      << missing.status().message();
  auto same = BuildComparisonReport(**db, "cilrs", "cilrs");
  ASSERT_FALSE(same.ok());
  EXPECT_EQ(same.status().code(), StatusCode::kInvalidArgument);
}

TEST(Report, AnEmptyStudyFileGivesEmptyTables) {
  auto db = Db::Open(":memory:");
  ASSERT_TRUE(db.ok());
  auto report = BuildReport(**db);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  const std::string md = RenderMarkdown(*report);
  EXPECT_NE(md.find("(no rows yet)"), std::string::npos);
  EXPECT_TRUE(report->bars.empty());
}

TEST(Format, Rates) {
  EXPECT_EQ(FormatRate(26), "26");
  EXPECT_EQ(FormatRate(16.666666), "16.67");
  EXPECT_EQ(FormatRate(0), "0");
  EXPECT_EQ(FormatRate(56.5), "56.5");
  EXPECT_EQ(Fixed2(41.2), "41.20");
  EXPECT_EQ(Fixed2(-0.001), "0.00");
}

}  // namespace
}  // namespace vabs::results
