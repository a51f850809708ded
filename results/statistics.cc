// Reference statistics, SQL aggregates and annotation cost.
#include "results/statistics.h"

#include <sqlite3.h>

#include <cmath>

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

double StudentT975(int df) {
  // Must match the t_quantiles rows of migration v2: a df between rows takes the row below.
  static constexpr struct {
    int df;
    double t;
  } kTable[] = {{1, 12.7062},     {2, 4.3027},  {3, 3.1824},  {4, 2.7764},  {5, 2.5706},
                {6, 2.4469},      {7, 2.3646},  {8, 2.3060},  {9, 2.2622},  {10, 2.2281},
                {11, 2.2010},     {12, 2.1788}, {13, 2.1604}, {14, 2.1448}, {15, 2.1314},
                {16, 2.1199},     {17, 2.1098}, {18, 2.1009}, {19, 2.0930}, {20, 2.0860},
                {25, 2.0595},     {30, 2.0423}, {40, 2.0211}, {60, 2.0003}, {120, 1.9799},
                {1000000, 1.9600}};
  VABS_CHECK(df >= 1);
  double t = kTable[0].t;
  for (const auto& row : kTable) {
    if (row.df > df) break;
    t = row.t;
  }
  return t;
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
