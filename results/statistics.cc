// Reference statistics, SQL aggregates and annotation cost.
#include "results/statistics.h"

#include <sqlite3.h>

#include <algorithm>
#include <cmath>

#include "shared/rng.h"

namespace vabs::results {
namespace {

// Welford's running moments: the state of one aggregate call.
struct Moments {
  int64_t n = 0;
  double mean = 0.0;
  double m2 = 0.0;
};

void MomentsStep(sqlite3_context* ctx, int argc, sqlite3_value** argv) {
  if (sqlite3_value_type(argv[0]) == SQLITE_NULL) return;
  auto* m = static_cast<Moments*>(sqlite3_aggregate_context(ctx, sizeof(Moments)));
  if (m == nullptr) {
    sqlite3_result_error_nomem(ctx);
    return;
  }
  const double x = sqlite3_value_double(argv[0]);
  ++m->n;
  const double delta = x - m->mean;
  m->mean += delta / static_cast<double>(m->n);
  m->m2 += delta * (x - m->mean);
}

// `which`: 0 variance, 1 std, 2 cv; passed as the function's user data.
void MomentsFinal(sqlite3_context* ctx) {
  auto* m = static_cast<Moments*>(sqlite3_aggregate_context(ctx, 0));
  const auto which = reinterpret_cast<intptr_t>(sqlite3_user_data(ctx));
  if (m == nullptr || m->n < 2) {
    sqlite3_result_null(ctx);
    return;
  }
  const double variance = m->m2 / static_cast<double>(m->n - 1);
  if (which == 0) {
    sqlite3_result_double(ctx, variance);
  } else if (which == 1) {
    sqlite3_result_double(ctx, std::sqrt(variance));
  } else if (m->mean == 0.0) {
    sqlite3_result_null(ctx);
  } else {
    sqlite3_result_double(ctx, std::sqrt(variance) / m->mean);
  }
}

void SqrtFunc(sqlite3_context* ctx, int argc, sqlite3_value** argv) {
  if (sqlite3_value_type(argv[0]) == SQLITE_NULL) return sqlite3_result_null(ctx);
  const double x = sqlite3_value_double(argv[0]);
  if (x < 0) return sqlite3_result_null(ctx);  // as SQLite's own sqrt
  sqlite3_result_double(ctx, std::sqrt(x));
}

int ClassCount(proto::ClassSet set) { return static_cast<int>(set); }

// Continued fraction of the regularized incomplete beta function (modified Lentz).
double BetaContinuedFraction(double a, double b, double x) {
  constexpr double kTiny = 1e-300;
  double c = 1.0, d = 1.0 - (a + b) * x / (a + 1.0);
  if (std::abs(d) < kTiny) d = kTiny;
  d = 1.0 / d;
  double h = d;
  for (int m = 1; m <= 500; ++m) {
    const double m2 = 2.0 * m;
    double aa = m * (b - m) * x / ((a - 1.0 + m2) * (a + m2));
    d = 1.0 + aa * d;
    c = 1.0 + aa / c;
    if (std::abs(d) < kTiny) d = kTiny;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    h *= d * c;
    aa = -(a + m) * (a + b + m) * x / ((a + m2) * (a + 1.0 + m2));
    d = 1.0 + aa * d;
    c = 1.0 + aa / c;
    if (std::abs(d) < kTiny) d = kTiny;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double delta = d * c;
    h *= delta;
    if (std::abs(delta - 1.0) < 1e-15) break;
  }
  return h;
}

// I_x(a, b).
double RegularizedBeta(double a, double b, double x) {
  if (x <= 0.0) return 0.0;
  if (x >= 1.0) return 1.0;
  const double front = std::exp(std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) +
                                a * std::log(x) + b * std::log1p(-x));
  if (x < (a + 1.0) / (a + b + 2.0)) return front * BetaContinuedFraction(a, b, x) / a;
  return 1.0 - front * BetaContinuedFraction(b, a, 1.0 - x) / b;
}

// Student's t CDF at t >= 0.
double StudentTCdf(double t, double df) {
  return 1.0 - 0.5 * RegularizedBeta(df / 2.0, 0.5, df / (df + t * t));
}

double Mean(const std::vector<double>& v) {
  double sum = 0.0;
  for (double x : v) sum += x;
  return sum / static_cast<double>(v.size());
}

double SampleVariance(const std::vector<double>& v, double mean) {
  double ss = 0.0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return ss / static_cast<double>(v.size() - 1);
}

// The q-quantile of sorted values, linear between order statistics (R's type 7).
double Quantile(const std::vector<double>& sorted, double q) {
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

}  // namespace

Summary Summarize(const std::vector<double>& values) {
  Summary s;
  s.n = static_cast<int>(values.size());
  if (s.n == 0) return s;
  double sum = 0.0;
  for (double v : values) sum += v;
  s.mean = sum / s.n;
  if (s.n < 2) return s;
  double ss = 0.0;
  for (double v : values) ss += (v - s.mean) * (v - s.mean);
  s.std = std::sqrt(ss / (s.n - 1));
  if (s.mean != 0.0) s.cv = *s.std / s.mean;
  s.ci95 = StudentT975(s.n - 1) * *s.std / std::sqrt(static_cast<double>(s.n));
  return s;
}

const std::vector<TQuantile>& StudentT975Table() {
  static const std::vector<TQuantile> kTable = {
      {1, 12.7062}, {2, 4.3027},  {3, 3.1824},  {4, 2.7764},  {5, 2.5706},  {6, 2.4469},
      {7, 2.3646},  {8, 2.3060},  {9, 2.2622},  {10, 2.2281}, {11, 2.2010}, {12, 2.1788},
      {13, 2.1604}, {14, 2.1448}, {15, 2.1314}, {16, 2.1199}, {17, 2.1098}, {18, 2.1009},
      {19, 2.0930}, {20, 2.0860}, {25, 2.0595}, {30, 2.0423}, {40, 2.0211}, {60, 2.0003},
      {120, 1.9799}, {1000000, 1.9600}};
  return kTable;
}

double StudentT975(int df) {
  // A df between rows takes the row below (a slightly wider, conservative interval).
  VABS_CHECK(df >= 1);
  const auto& table = StudentT975Table();
  double t = table[0].t975;
  for (const auto& row : table) {
    if (row.df > df) break;
    t = row.t975;
  }
  return t;
}

double BinomialVariance(double success_pct, double episodes) {
  if (episodes < 2) return 0.0;
  const double p = success_pct / 100.0;
  return 1e4 * p * (1.0 - p) / (episodes - 1.0);
}

double VarianceOfMean(const std::vector<double>& variances) {
  if (variances.empty()) return 0.0;
  double sum = 0.0;
  for (double v : variances) sum += v;
  return sum / (static_cast<double>(variances.size()) * variances.size());
}

EvaluationNoise EvaluationNoiseOf(const std::vector<double>& success,
                                  const std::vector<double>& variances) {
  VABS_CHECK(success.size() == variances.size());
  EvaluationNoise out;
  if (success.empty()) return out;
  for (double v : variances) out.binomial_variance += v;
  out.binomial_variance /= static_cast<double>(variances.size());
  const Summary s = Summarize(success);
  if (s.std) {
    out.seed_variance = *s.std * *s.std;
    if (*out.seed_variance > 0) out.share = out.binomial_variance / *out.seed_variance;
  }
  return out;
}

double StudentTQuantile(double q, double df) {
  VABS_CHECK(df > 0.0 && q > 0.5 && q < 1.0);
  // Bisection on the CDF: monotone, and 200 halvings of [0, 1e7] are far below 1e-10.
  double lo = 0.0, hi = 1.0;
  while (StudentTCdf(hi, df) < q && hi < 1e7) hi *= 2.0;
  for (int i = 0; i < 200 && hi - lo > 1e-12 * std::max(1.0, hi); ++i) {
    const double mid = 0.5 * (lo + hi);
    (StudentTCdf(mid, df) < q ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

double WelchDf(double var_a, int n_a, double var_b, int n_b) {
  const double ua = var_a / n_a, ub = var_b / n_b;
  const double denominator = ua * ua / (n_a - 1) + ub * ub / (n_b - 1);
  // Both spreads zero: no variance to weigh; the pooled df is the natural limit.
  if (denominator <= 0.0) return static_cast<double>(n_a + n_b - 2);
  return (ua + ub) * (ua + ub) / denominator;
}

std::optional<int> SeedsPerSideNeeded(double diff, double var_a, double var_b) {
  if (diff == 0.0) return std::nullopt;
  const double spread = var_a + var_b;
  if (spread <= 0.0) return 2;  // no spread: any two seeds per side separate the means
  for (int n = 2; n <= kMaxSeedsNeeded; ++n) {
    const double df = WelchDf(var_a, n, var_b, n);
    if (StudentTQuantile(0.975, df) * std::sqrt(spread / n) < std::abs(diff)) return n;
  }
  return kMaxSeedsNeeded + 1;
}

std::optional<double> ProbabilityOfImprovement(const std::vector<double>& a,
                                               const std::vector<double>& b) {
  if (a.empty() || b.empty()) return std::nullopt;
  double wins = 0.0;
  for (double x : a) {
    for (double y : b) wins += x > y ? 1.0 : (x == y ? 0.5 : 0.0);
  }
  return wins / (static_cast<double>(a.size()) * static_cast<double>(b.size()));
}

Comparison Compare(const std::vector<double>& a, const std::vector<double>& b, uint64_t seed,
                   int resamples) {
  Comparison c;
  c.n_a = static_cast<int>(a.size());
  c.n_b = static_cast<int>(b.size());
  if (a.empty() || b.empty()) return c;
  c.mean_a = Mean(a);
  c.mean_b = Mean(b);
  c.diff = c.mean_a - c.mean_b;
  c.p_improvement = ProbabilityOfImprovement(a, b);
  if (c.n_a >= 2 && c.n_b >= 2) {
    const double var_a = SampleVariance(a, c.mean_a), var_b = SampleVariance(b, c.mean_b);
    const double se = std::sqrt(var_a / c.n_a + var_b / c.n_b);
    c.welch_df = WelchDf(var_a, c.n_a, var_b, c.n_b);
    const double half = StudentTQuantile(0.975, *c.welch_df) * se;
    c.welch_lo = c.diff - half;
    c.welch_hi = c.diff + half;
    const auto needed = SeedsPerSideNeeded(c.diff, var_a, var_b);
    if (needed) {
      c.seeds_needed_capped = *needed > kMaxSeedsNeeded;
      c.seeds_needed = std::min(*needed, kMaxSeedsNeeded);
    }
  }
  if (resamples <= 0) return c;
  // Stratified bootstrap: each side is resampled with replacement over its own seeds.
  Rng rng(seed);
  std::vector<double> diffs(static_cast<size_t>(resamples));
  for (auto& d : diffs) {
    double sa = 0.0, sb = 0.0;
    for (int i = 0; i < c.n_a; ++i) sa += a[rng.Below(a.size())];
    for (int i = 0; i < c.n_b; ++i) sb += b[rng.Below(b.size())];
    d = sa / c.n_a - sb / c.n_b;
  }
  std::sort(diffs.begin(), diffs.end());
  c.resamples = resamples;
  c.boot_lo = Quantile(diffs, 0.025);
  c.boot_hi = Quantile(diffs, 0.975);
  return c;
}

Status RegisterStatisticsFunctions(Db& db) {
  sqlite3* raw = db.raw();
  const int flags = SQLITE_UTF8 | SQLITE_DETERMINISTIC;
  const struct {
    const char* name;
    intptr_t which;
  } kAggregates[] = {{"variance_samp", 0}, {"stddev_samp", 1}, {"cv", 2}};
  for (const auto& a : kAggregates) {
    if (sqlite3_create_function_v2(raw, a.name, 1, flags, reinterpret_cast<void*>(a.which), nullptr,
                                   MomentsStep, MomentsFinal, nullptr) != SQLITE_OK) {
      return Status::Internal(std::string("registering SQL aggregate ") + a.name + " on " +
                              db.path() + ": " + sqlite3_errmsg(raw));
    }
  }
  // The views need sqrt(); Debian's SQLite has it, a build without math functions does not.
  if (!db.Prepare("SELECT sqrt(4.0)").ok()) {
    if (sqlite3_create_function_v2(raw, "sqrt", 1, flags, nullptr, SqrtFunc, nullptr, nullptr,
                                   nullptr) != SQLITE_OK) {
      return Status::Internal("registering SQL function sqrt on " + db.path() + ": " +
                              sqlite3_errmsg(raw));
    }
  }
  return Status::Ok();
}

Result<AnnotationCost> AnnotationCostOf(const proto::Variant& variant) {
  AnnotationCost c;
  c.variant = variant.name();
  switch (variant.abstraction_case()) {
    case proto::Variant::kRgb:
      c.kind = "rgb";
      break;
    case proto::Variant::kPrivileged:
      c.kind = "privileged";
      c.classes = ClassCount(variant.privileged().classes());
      break;
    case proto::Variant::kStandard:
      c.kind = "standard";
      c.classes = ClassCount(variant.standard().classes());
      c.images = variant.standard().labelled_images();
      c.seconds_per_unit = kFineSecondsPerImageClass;
      if (c.classes == 0) {
        return Status::InvalidArgument("variant \"" + variant.name() +
                                       "\": standard abstraction without classes; set "
                                       "standard { classes: SIX } (FIVE, SIX, SEVEN, FOURTEEN)");
      }
      break;
    case proto::Variant::kHybrid:
      c.kind = "hybrid";
      c.classes = 6;  // road and lane marking as polygons, 4 thing classes as boxes
      c.images = variant.hybrid().labelled_images();
      c.seconds_per_unit = kCoarseSecondsPerImageClass;
      break;
    case proto::Variant::ABSTRACTION_NOT_SET:
      return Status::InvalidArgument("variant \"" + variant.name() +
                                     "\" has no abstraction; add one of rgb {}, privileged {}, "
                                     "standard {} or hybrid {}");
  }
  c.hours = c.classes * static_cast<double>(c.images) * c.seconds_per_unit / 3600.0;
  return c;
}

std::vector<AnnotationCost> PaperTableI() {
  std::vector<AnnotationCost> rows;
  auto add = [&](const char* name, proto::ClassSet classes, int images) {
    proto::Variant v;
    v.set_name(name);
    v.mutable_standard()->set_classes(classes);
    v.mutable_standard()->set_labelled_images(images);
    rows.push_back(*AnnotationCostOf(v));
  };
  add("standard_large_14", proto::FOURTEEN, 6400);
  add("standard_large", proto::SIX, 6400);
  add("standard", proto::SIX, 1600);
  add("standard_small", proto::SIX, 400);
  proto::Variant hybrid;
  hybrid.set_name("hybrid");
  hybrid.mutable_hybrid()->set_labelled_images(1600);
  hybrid.mutable_hybrid()->set_label_error_px(32);
  rows.push_back(*AnnotationCostOf(hybrid));
  return rows;
}

Status RecordAnnotationCosts(Db& db, int64_t study_id, const proto::StudySpec& spec) {
  VABS_ASSIGN_OR_RETURN(Statement st,
                        db.Prepare("INSERT OR REPLACE INTO annotation_cost(study_id, variant, "
                                   "kind, classes, images, seconds_per_unit, hours) "
                                   "VALUES (?, ?, ?, ?, ?, ?, ?)"));
  for (const auto& variant : spec.variant()) {
    VABS_ASSIGN_OR_RETURN(AnnotationCost c, AnnotationCostOf(variant));
    st.Bind(1, study_id).Bind(2, c.variant).Bind(3, c.kind).Bind(4, c.classes);
    st.Bind(5, c.images).Bind(6, c.seconds_per_unit).Bind(7, c.hours);
    VABS_RETURN_IF_ERROR(st.Run());
  }
  return Status::Ok();
}

}  // namespace vabs::results
