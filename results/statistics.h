// Statistics across training seeds (paper Table II) and annotation cost (paper Table I).
// The study file's views compute the same figures in plain SQL (results/views.cc); this
// is the reference implementation they are tested against, plus the SQL functions that plain
// SQLite lacks, registered on vabs's own connections.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "results/db.h"
#include "shared/proto/study.pb.h"
#include "shared/status.h"

namespace vabs::results {

// Mean, sample standard deviation (n - 1), CV = std / mean and the half-width of the 95 %
// Student t interval of the mean. std and ci95 are empty for n < 2; cv for a zero mean.
struct Summary {
  int n = 0;
  double mean = 0.0;
  std::optional<double> std;
  std::optional<double> cv;
  std::optional<double> ci95;
};

// Summarises `values` (two-pass, numerically stable). An empty input gives n = 0.
Summary Summarize(const std::vector<double>& values);

// t(0.975, df) for df >= 1, the same table as the t_quantiles table of the study file.
double StudentT975(int df);

// The rows StudentT975 reads: t(0.975, df) at the tabulated df, ascending. The study file's
// t_quantiles table holds the same rows (results/views.h), for the seed_stats view.
struct TQuantile {
  int df;
  double t975;
};
const std::vector<TQuantile>& StudentT975Table();

// How much of a cell's spread across training seeds its evaluation alone would cause. Each
// seed's success rate is a binomial proportion over its episodes: even a perfectly repeatable
// training would spread the seeds by the binomial variance p (1 - p) / n. Per seed it is
// estimated without bias as p (1 - p) / (n - 1), in points²; the cell's is their mean.
struct EvaluationNoise {
  double binomial_variance = 0.0;    // points², the mean over the seeds
  std::optional<double> seed_variance;  // points², sample variance of the seeds' rates (n >= 2)
  // binomial_variance / seed_variance (may exceed 1 by chance); empty without a seed variance.
  std::optional<double> share;
};
// success: per seed, percent; variances: per seed, the binomial variance of that rate (points²,
// BinomialVariance, or VarianceOfMean for a mean of cells).
EvaluationNoise EvaluationNoiseOf(const std::vector<double>& success,
                                  const std::vector<double>& variances);
// The binomial variance of one seed's rate (points²), as above; 0 for fewer than 2 episodes.
double BinomialVariance(double success_pct, double episodes);
// The noise of a mean over cells (the paper's overall "O", the mean of the densities): the
// variance of a mean of independent rates, sum of the cells' variances / cells².
double VarianceOfMean(const std::vector<double>& variances);

// t(q, df) for a real df > 0 and 0.5 < q < 1 (the inverse of Student's t CDF, through the
// regularized incomplete beta function; accurate to ~1e-10). Welch's df is not an integer.
double StudentTQuantile(double q, double df);

// The difference of two variants' mean success rates across training seeds (docs/results.md):
// a comparison of A against B in one cell (town, weather split, density).
struct Comparison {
  int n_a = 0, n_b = 0;
  double mean_a = 0.0, mean_b = 0.0;
  double diff = 0.0;  // mean_a - mean_b
  // Welch's t interval (unequal variances, Welch-Satterthwaite df); empty when a side has
  // fewer than 2 seeds.
  std::optional<double> welch_lo, welch_hi, welch_df;
  // Percentile interval of the stratified bootstrap (each side resampled over its own seeds);
  // empty when a side has no seed.
  std::optional<double> boot_lo, boot_hi;
  int resamples = 0;
  // P(A > B) over all nA x nB seed pairs, ties counting 1/2 (rliable's probability of
  // improvement); empty when a side has no seed.
  std::optional<double> p_improvement;
  // Training seeds per side at which the Welch interval would exclude zero, if the observed
  // difference and spreads held (SeedsPerSideNeeded); empty when it cannot be computed
  // (a side with fewer than 2 seeds, or a zero difference), seeds_needed_capped when more
  // than kMaxSeedsNeeded would be needed.
  std::optional<int> seeds_needed;
  bool seeds_needed_capped = false;
};

constexpr int kBootstrapResamples = 10000;
constexpr int kMaxSeedsNeeded = 1000;

// Compares the per-seed values `a` and `b`. The bootstrap draws from Rng(seed): the same
// inputs and seed give the same interval.
Comparison Compare(const std::vector<double>& a, const std::vector<double>& b,
                   uint64_t seed = 2020, int resamples = kBootstrapResamples);

// Welch-Satterthwaite degrees of freedom of the difference of two means with sample
// variances var_a, var_b over n_a, n_b values.
double WelchDf(double var_a, int n_a, double var_b, int n_b);

// The smallest n >= 2 training seeds per side with
//   t(0.975, df(n)) * sqrt((var_a + var_b) / n) < |diff|,   df(n) = WelchDf(var_a, n, var_b, n),
// i.e. the seeds each side needs for the 95 % Welch interval of an observed difference `diff`
// to exclude zero at the observed spreads (a planning figure at ~50 % power, not a power
// analysis). Empty for diff = 0; kMaxSeedsNeeded + 1 when more would be needed.
std::optional<int> SeedsPerSideNeeded(double diff, double var_a, double var_b);

// P(A > B) over all pairs (a_i, b_j), a tie counting 1/2. Empty if a side is empty.
std::optional<double> ProbabilityOfImprovement(const std::vector<double>& a,
                                               const std::vector<double>& b);

// Registers on `db`: the aggregates stddev_samp(x), variance_samp(x) and cv(x) (std / mean),
// and sqrt(x) where this SQLite was built without its math functions. NULLs are skipped;
// fewer than two values give NULL. Thread safety: as the connection.
Status RegisterStatisticsFunctions(Db& db);

// One row of Table I: what annotating a variant's perception training set costs.
struct AnnotationCost {
  std::string variant;
  std::string kind;               // rgb | privileged | standard | hybrid
  int classes = 0;                // classes of the abstraction (0 for rgb)
  int images = 0;                 // images a person labels (0 for rgb / privileged)
  double seconds_per_unit = 0.0;  // per image per class
  double hours = 0.0;
};

// Fine masks cost 300 s per image per class, boxes / 32-px polygons 20 s (Zlateski et al.,
// docs/design.md). A hybrid variant annotates 6 classes (2 coarse polygons + 4 box classes).
constexpr double kFineSecondsPerImageClass = 300.0;
constexpr double kCoarseSecondsPerImageClass = 20.0;

// Cost of one variant. rgb and privileged cost nothing (no labels, or the simulator's).
// InvalidArgument if the variant has no abstraction or a standard variant no class set.
Result<AnnotationCost> AnnotationCostOf(const proto::Variant& variant);

// The paper's Table I rows as this formula gives them (7466.7, 3200, 800, 200, 53.3 h; the
// paper prints them rounded: 7500, 3200, 800, 200, 50).
std::vector<AnnotationCost> PaperTableI();

// Writes the annotation_cost rows of every variant of `spec` for `study_id` (replacing any
// present). For the coordinator when it registers a study; the caller owns the transaction.
Status RecordAnnotationCosts(Db& db, int64_t study_id, const proto::StudySpec& spec);

}  // namespace vabs::results
