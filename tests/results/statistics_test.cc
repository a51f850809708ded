// Statistics: the paper's Table II through our statistics (golden), the SQL aggregates and
// views against the reference implementation, and annotation cost (Table I).
#include "results/statistics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "results/report.h"
#include "study_fixture.h"

namespace vabs::results {
namespace {

using testing::PaperRow;

// The paper prints two decimals, mostly rounded but sometimes truncated (e.g. Hybrid R std
// 3.5777 is printed 3.57, CILRS E std 8.786 is printed 8.79): a printed value must be one of
// the two.
void ExpectPrinted(double computed, double printed, const std::string& what) {
  const double rounded = std::round(computed * 100.0) / 100.0;
  const double truncated = std::floor(computed * 100.0 + 1e-9) / 100.0;
  EXPECT_TRUE(std::abs(rounded - printed) < 1e-9 || std::abs(truncated - printed) < 1e-9)
      << what << ": computed " << computed << ", paper prints " << printed;
}

std::unique_ptr<Db> OpenFixture(int cilrs_seeds = 5) {
  auto db = Db::Open(":memory:");
  VABS_CHECK(db.ok());
  VABS_CHECK(RegisterStatisticsFunctions(**db).ok());
  Status s = testing::WriteFixtureStudy(**db, cilrs_seeds);
  if (!s.ok()) std::fprintf(stderr, "%s\n", s.ToString().c_str());
  VABS_CHECK(s.ok());
  return std::move(db).value();
}

TEST(Summarize, PaperTableIIIGolden) {
  auto rows = testing::PaperTableII();
  for (const auto& r : testing::PaperTableIIIOverall()) rows.push_back(r);
  for (const PaperRow& row : rows) {
    const Summary s = Summarize(row.per_seed);
    const std::string what = std::string(row.variant) + " " + row.density;
    EXPECT_EQ(s.n, 5);
    ExpectPrinted(s.mean, row.mean, what + " mean");
    ASSERT_TRUE(s.std && s.cv) << what;
    ExpectPrinted(*s.std, row.std, what + " std");
    ExpectPrinted(*s.cv, row.cv, what + " cv");
  }
  // The design's example, exactly: CILRS Empty 26, 44, 42, 48, 46 -> 41.20, 8.79, 0.21.
  const Summary s = Summarize({26, 44, 42, 48, 46});
  EXPECT_EQ(Fixed2(s.mean), "41.20");
  EXPECT_EQ(Fixed2(*s.std), "8.79");
  EXPECT_EQ(Fixed2(*s.cv), "0.21");
  // 95 % CI half-width: t(0.975, 4) * std / sqrt(5).
  EXPECT_NEAR(*s.ci95, 2.7764 * 8.786353 / std::sqrt(5.0), 1e-4);
}

TEST(Summarize, EdgeCases) {
  EXPECT_EQ(Summarize({}).n, 0);
  const Summary one = Summarize({42});
  EXPECT_EQ(one.mean, 42);
  EXPECT_FALSE(one.std.has_value());
  EXPECT_FALSE(one.ci95.has_value());
  const Summary zeros = Summarize({0, 0, 0});
  EXPECT_EQ(*zeros.std, 0.0);
  EXPECT_FALSE(zeros.cv.has_value());  // CV of a zero mean is undefined, not inf
}

// The paper's E / R / D rows put through the study file's views give its printed figures.
TEST(SeedStatsView, PaperTableIIIGoldenThroughTheDatabase) {
  auto db = OpenFixture();
  for (const PaperRow& row : testing::PaperTableII()) {
    const std::string what = std::string(row.variant) + " " + row.density;
    auto per_seed = db->Prepare(
        "SELECT training_seed, success FROM seed_rates WHERE variant = ? AND density = ? "
        "ORDER BY training_seed");
    ASSERT_TRUE(per_seed.ok());
    per_seed->Bind(1, row.variant).Bind(2, row.density);
    for (int s = 0; s < 5; ++s) {
      ASSERT_TRUE(*per_seed->Step()) << what;
      EXPECT_EQ(per_seed->ColumnInt(0), s + 1);
      EXPECT_NEAR(per_seed->ColumnDouble(1), row.per_seed[s], 1e-9) << what;
    }
    auto st = db->Prepare(
        "SELECT seeds, planned_seeds, mean, std, cv FROM seed_stats WHERE variant = ? AND "
        "density = ?");
    ASSERT_TRUE(st.ok());
    st->Bind(1, row.variant).Bind(2, row.density);
    ASSERT_TRUE(*st->Step()) << what;
    EXPECT_EQ(st->ColumnInt(0), 5);
    EXPECT_EQ(st->ColumnInt(1), 5);
    ExpectPrinted(st->ColumnDouble(2), row.mean, what + " mean");
    ExpectPrinted(st->ColumnDouble(3), row.std, what + " std");
    ExpectPrinted(st->ColumnDouble(4), row.cv, what + " cv");
    // The view's sum-of-squares std agrees with the two-pass reference.
    const Summary ref = Summarize(row.per_seed);
    EXPECT_NEAR(st->ColumnDouble(3), *ref.std, 1e-9) << what;
  }
}

// The registered aggregates on the printed O rows, and against Summarize.
TEST(Aggregates, StddevSampAndCvMatchTheReference) {
  auto db = OpenFixture();
  ASSERT_TRUE(db->Exec("CREATE TEMP TABLE xs(grp TEXT, x REAL)").ok());
  for (const PaperRow& row : testing::PaperTableIIIOverall()) {
    for (double x : row.per_seed) {
      auto ins = db->Prepare("INSERT INTO xs VALUES (?, ?)");
      ASSERT_TRUE(ins.ok());
      ASSERT_TRUE(ins->Bind(1, row.variant).Bind(2, x).Run().ok());
    }
  }
  ASSERT_TRUE(db->Exec("INSERT INTO xs VALUES ('single', 5), ('nulls', NULL), ('nulls', 3)").ok());
  auto st = db->Prepare(
      "SELECT grp, avg(x), stddev_samp(x), cv(x), variance_samp(x) FROM xs GROUP BY grp");
  ASSERT_TRUE(st.ok());
  std::map<std::string, int> seen;
  while (*st->Step()) {
    const std::string grp = st->ColumnText(0);
    ++seen[grp];
    if (grp == "single" || grp == "nulls") {
      EXPECT_TRUE(st->ColumnIsNull(2)) << grp << ": one value has no sample std";
      EXPECT_TRUE(st->ColumnIsNull(3)) << grp;
      continue;
    }
    for (const PaperRow& row : testing::PaperTableIIIOverall()) {
      if (grp != row.variant) continue;
      const Summary ref = Summarize(row.per_seed);
      EXPECT_NEAR(st->ColumnDouble(2), *ref.std, 1e-12);
      EXPECT_NEAR(st->ColumnDouble(3), *ref.cv, 1e-12);
      EXPECT_NEAR(st->ColumnDouble(4), *ref.std * *ref.std, 1e-9);
      ExpectPrinted(st->ColumnDouble(1), row.mean, grp + " O mean");
      ExpectPrinted(st->ColumnDouble(2), row.std, grp + " O std");
      ExpectPrinted(st->ColumnDouble(3), row.cv, grp + " O cv");
    }
  }
  EXPECT_EQ(seen.size(), 4u);
}

TEST(StudentT, MatchesTheDatabaseTable) {
  auto db = OpenFixture();
  for (int df : {1, 2, 4, 9, 10, 22, 30, 45, 200}) {
    auto st = db->Prepare("SELECT t975 FROM t_quantiles WHERE df <= ? ORDER BY df DESC LIMIT 1");
    ASSERT_TRUE(st.ok());
    st->Bind(1, df);
    ASSERT_TRUE(*st->Step());
    EXPECT_DOUBLE_EQ(st->ColumnDouble(0), StudentT975(df)) << "df " << df;
  }
  EXPECT_NEAR(StudentT975(4), 2.776, 1e-3);
  EXPECT_NEAR(StudentT975(100000000), 1.96, 1e-9);
}

// The 95 % CI of the view equals the reference one.
TEST(SeedStatsView, ConfidenceIntervalMatchesReference) {
  auto db = OpenFixture();
  auto st =
      db->Prepare("SELECT ci95 FROM seed_stats WHERE variant = 'cilrs' AND density = 'empty'");
  ASSERT_TRUE(st.ok());
  ASSERT_TRUE(*st->Step());
  EXPECT_NEAR(st->ColumnDouble(0), *Summarize({26, 44, 42, 48, 46}).ci95, 1e-9);
}

// A seed whose training failed will never be evaluated: its cells count it as failed, not
// as still to come (docs/design.md: a dropped seed must not silently shrink the std).
TEST(SeedStatsView, AFailedTrainingFailsItsEvaluations) {
  auto db = OpenFixture(/*cilrs_seeds=*/3);
  ASSERT_TRUE(db->Exec("UPDATE jobs SET state = 'failed' WHERE key = 'train_policy/cilrs/5'").ok());
  for (const char* density : {"empty", "regular", "dense"}) {
    ASSERT_TRUE(db->Exec(std::string("INSERT INTO job_inputs VALUES ('evaluate/cilrs/5/") +
                         density + "/0', 'train_policy/cilrs/5')")
                    .ok());
  }
  auto st = db->Prepare(
      "SELECT seeds, planned_seeds, failed_seeds FROM seed_stats WHERE variant = 'cilrs' "
      "AND density = ?");
  ASSERT_TRUE(st.ok());
  for (const char* density : {"empty", "overall"}) {
    st->Bind(1, density);
    ASSERT_TRUE(*st->Step()) << density;
    EXPECT_EQ(st->ColumnInt(0), 3) << density;
    EXPECT_EQ(st->ColumnInt(1), 5) << density;
    EXPECT_EQ(st->ColumnInt(2), 1) << density;  // seed 5; seed 4 is still pending
    st->Reset();
  }
}

// A cell none of whose seeds finished is a row of seed_stats (seeds 0, statistics
// NULL), so the documented shell query lists the cells the report prints as "0/5 seeds".
TEST(SeedStatsView, ACellWithNoFinishedSeedIsARow) {
  auto db = OpenFixture(/*cilrs_seeds=*/3);  // hybrid: no seed finished
  for (const char* density : {"empty", "overall"}) {
    auto st = db->Prepare(
        "SELECT seeds, planned_seeds, mean IS NULL, std IS NULL FROM seed_stats "
        "WHERE variant = 'hybrid' AND density = ?");
    ASSERT_TRUE(st.ok());
    st->Bind(1, std::string(density));
    ASSERT_TRUE(*st->Step()) << density << ": no row for a cell with no finished seed";
    EXPECT_EQ(st->ColumnInt(0), 0) << density;
    EXPECT_EQ(st->ColumnInt(1), 5) << density;
    EXPECT_EQ(st->ColumnInt(2), 1) << density;
    EXPECT_EQ(st->ColumnInt(3), 1) << density;
  }
  // The report says the same of that cell.
  auto report = BuildReport(*db);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  bool found = false;
  for (const auto& t : report->tables) {
    for (const auto& r : t.records) {
      if (t.id == "table2" && r["variant"] == "hybrid" && r["density"] == "empty") {
        found = true;
        EXPECT_EQ(r["seeds"], 0);
        EXPECT_EQ(r["planned_seeds"], 5);
        EXPECT_TRUE(r["mean"].is_null());
      }
    }
  }
  EXPECT_TRUE(found);
}

TEST(AnnotationCost, PaperTableI) {
  const auto rows = PaperTableI();
  ASSERT_EQ(rows.size(), 5u);
  // Our formula, then the paper's printed (rounded) hours.
  const double expected[] = {14 * 6400 * 300 / 3600.0, 3200, 800, 200, 6 * 1600 * 20 / 3600.0};
  const double printed[] = {7500, 3200, 800, 200, 50};
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_NEAR(rows[i].hours, expected[i], 1e-9) << rows[i].variant;
    EXPECT_NEAR(rows[i].hours, printed[i], 0.07 * printed[i]) << rows[i].variant;
  }
  EXPECT_EQ(rows[0].classes, 14);
  EXPECT_EQ(rows[4].kind, "hybrid");
  EXPECT_EQ(rows[4].seconds_per_unit, 20.0);
  // The paper: Hybrid is ~15x cheaper than Standard (800 h vs ~50 h).
  EXPECT_NEAR(rows[2].hours / rows[4].hours, 15.0, 0.1);
}

TEST(AnnotationCost, RgbPrivilegedAndErrors) {
  proto::Variant rgb;
  rgb.set_name("rgb");
  rgb.mutable_rgb();
  EXPECT_EQ(AnnotationCostOf(rgb)->hours, 0.0);
  proto::Variant priv;
  priv.set_name("priv6");
  priv.mutable_privileged()->set_classes(proto::SIX);
  EXPECT_EQ(AnnotationCostOf(priv)->hours, 0.0);
  EXPECT_EQ(AnnotationCostOf(priv)->classes, 6);
  proto::Variant none;
  none.set_name("empty_variant");
  auto bad = AnnotationCostOf(none);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("empty_variant"), std::string::npos);
  proto::Variant no_classes;
  no_classes.set_name("std");
  no_classes.mutable_standard()->set_labelled_images(10);
  EXPECT_FALSE(AnnotationCostOf(no_classes).ok());
}

// t quantiles of real df; reference values from mpmath's regularized incomplete beta
// (30 digits), which is independent of this implementation.
TEST(StudentTQuantile, MatchesIndependentValues) {
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.706204736, 1e-7);
  EXPECT_NEAR(StudentTQuantile(0.975, 4), 2.776445105, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 7.5), 2.333039627, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 100), 1.983971519, 1e-8);
  // And the table of the study file at its integer rows (4 decimals).
  for (int df : {1, 2, 3, 5, 10, 20, 30, 60, 120}) {
    EXPECT_NEAR(StudentTQuantile(0.975, df), StudentT975(df), 1e-4) << "df " << df;
  }
}

// Welch on the paper's Table II, Empty: Hybrid 76 80 82 78 90 against CILRS 26 44 42 48 46.
// By hand: means 81.2 and 41.2, variances 29.2 and 77.2, se^2 = 29.2/5 + 77.2/5 = 21.28,
// df = 21.28^2 / (5.84^2/4 + 15.44^2/4) = 6.6472, t(0.975, 6.6472) = 2.3910:
// 40 +- 11.0265.
TEST(Compare, WelchOnThePapersEmptyRow) {
  const Comparison c = Compare({76, 80, 82, 78, 90}, {26, 44, 42, 48, 46});
  EXPECT_EQ(c.n_a, 5);
  EXPECT_EQ(c.n_b, 5);
  EXPECT_DOUBLE_EQ(c.diff, 40.0);
  ASSERT_TRUE(c.welch_df && c.welch_lo && c.welch_hi);
  EXPECT_NEAR(*c.welch_df, 6.647188689, 1e-8);
  EXPECT_NEAR(*c.welch_lo, 28.973457716, 1e-6);
  EXPECT_NEAR(*c.welch_hi, 51.026542284, 1e-6);
  // Every Hybrid seed beats every CILRS seed.
  EXPECT_EQ(*c.p_improvement, 1.0);
  // Already separated: two seeds per side would do.
  EXPECT_EQ(*c.seeds_needed, 2);
  // The bootstrap interval lies inside the range of possible resampled differences.
  ASSERT_TRUE(c.boot_lo && c.boot_hi);
  EXPECT_GT(*c.boot_lo, 76 - 48);
  EXPECT_LT(*c.boot_hi, 90 - 26);
  EXPECT_LT(*c.boot_lo, 40.0);
  EXPECT_GT(*c.boot_hi, 40.0);
}

TEST(Compare, ProbabilityOfImprovementCountsTiesAsHalf) {
  // Pairs of {1, 2, 3} with {2, 2, 4}: 1 wins none; 2 ties twice (1); 3 beats both 2s (2).
  EXPECT_DOUBLE_EQ(*ProbabilityOfImprovement({1, 2, 3}, {2, 2, 4}), 3.0 / 9.0);
  EXPECT_DOUBLE_EQ(*ProbabilityOfImprovement({5}, {5}), 0.5);
  EXPECT_FALSE(ProbabilityOfImprovement({}, {1}).has_value());
}

TEST(Compare, SeedsPerSideNeeded) {
  // A = 50 60 55, B = 48 58 50: diff 3, variances 25 and 28. With n per side,
  // df(n) = (n-1) 53^2 / (25^2 + 28^2); n = 23: t(0.975, 43.86) sqrt(53/23) = 3.060 > 3;
  // n = 24: t(0.975, 45.85) sqrt(53/24) = 2.991 < 3.
  EXPECT_EQ(*SeedsPerSideNeeded(3.0, 25.0, 28.0), 24);
  const Comparison c = Compare({50, 60, 55}, {48, 58, 50});
  EXPECT_EQ(*c.seeds_needed, 24);
  EXPECT_FALSE(c.seeds_needed_capped);
  EXPECT_NEAR(*c.welch_lo, -8.684640955, 1e-6);  // mpmath: df 3.98722
  EXPECT_NEAR(*c.p_improvement, 6.5 / 9.0, 1e-12);
  // No difference: no number of seeds separates it.
  EXPECT_FALSE(SeedsPerSideNeeded(0.0, 25.0, 28.0).has_value());
  // A tiny difference in a wide spread: more than the cap.
  EXPECT_EQ(*SeedsPerSideNeeded(0.01, 25.0, 28.0), kMaxSeedsNeeded + 1);
  const Comparison far = Compare({50.01, 60, 55}, {50, 60, 55});
  EXPECT_TRUE(far.seeds_needed_capped);
}

TEST(Compare, BootstrapIsSeededAndExactOnATinyCase) {
  // A = {0, 10} resampled: mean 0, 5, 10 with probability 1/4, 1/2, 1/4; B = {0}. So the
  // 2.5 % and 97.5 % quantiles of 10,000 draws are 0 and 10.
  const Comparison tiny = Compare({0, 10}, {0}, 7);
  EXPECT_EQ(*tiny.boot_lo, 0.0);
  EXPECT_EQ(*tiny.boot_hi, 10.0);
  EXPECT_FALSE(tiny.welch_lo.has_value());  // one seed of B: no Welch interval
  EXPECT_FALSE(tiny.seeds_needed.has_value());
  const std::vector<double> a = {26, 44, 42, 48, 46}, b = {24, 26, 30, 32, 40};
  const Comparison one = Compare(a, b, 99), again = Compare(a, b, 99), other = Compare(a, b, 98);
  EXPECT_EQ(*one.boot_lo, *again.boot_lo);
  EXPECT_EQ(*one.boot_hi, *again.boot_hi);
  EXPECT_EQ(one.resamples, kBootstrapResamples);
  EXPECT_NE(std::make_pair(*one.boot_lo, *one.boot_hi),
            std::make_pair(*other.boot_lo, *other.boot_hi));
  // Constant values: every resample gives the same difference.
  const Comparison flat = Compare({3, 3, 3}, {1, 1});
  EXPECT_EQ(*flat.boot_lo, 2.0);
  EXPECT_EQ(*flat.boot_hi, 2.0);
  EXPECT_EQ(*flat.welch_lo, 2.0);
  EXPECT_EQ(*flat.seeds_needed, 2);
}

}  // namespace
}  // namespace vabs::results

namespace vabs::results {
namespace {

TEST(EvaluationNoise, BinomialVarianceAgainstTheSeedSpread) {
  // 50 episodes at 30 %: p (1 - p) / 49 = 0.21 / 49, in points² 42.86.
  EXPECT_NEAR(BinomialVariance(30, 50), 42.857142857, 1e-6);
  EXPECT_EQ(BinomialVariance(0, 50), 0.0);
  EXPECT_EQ(BinomialVariance(100, 50), 0.0);
  EXPECT_EQ(BinomialVariance(50, 1), 0.0);
  // Seeds at 20 / 30 / 40 % over 50 episodes each: seed variance 100 points².
  const std::vector<double> v = {BinomialVariance(20, 50), BinomialVariance(30, 50),
                                 BinomialVariance(40, 50)};
  const EvaluationNoise n = EvaluationNoiseOf({20, 30, 40}, v);
  const double expected = (v[0] + v[1] + v[2]) / 3;
  EXPECT_NEAR(n.binomial_variance, expected, 1e-9);
  ASSERT_TRUE(n.seed_variance && n.share);
  EXPECT_NEAR(*n.seed_variance, 100.0, 1e-9);
  EXPECT_NEAR(*n.share, expected / 100.0, 1e-12);
  // Identical seeds: no seed variance, no share (not a division by zero).
  const EvaluationNoise same =
      EvaluationNoiseOf({25, 25}, {BinomialVariance(25, 16), BinomialVariance(25, 16)});
  EXPECT_GT(same.binomial_variance, 0.0);
  EXPECT_FALSE(same.share);
  // One seed: no variance across seeds.
  EXPECT_FALSE(EvaluationNoiseOf({25}, {BinomialVariance(25, 16)}).seed_variance);
  // The overall row of three densities: the mean's variance.
  EXPECT_NEAR(VarianceOfMean({9, 18, 27}), 54.0 / 9.0, 1e-12);
}

}  // namespace
}  // namespace vabs::results
