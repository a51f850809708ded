// Statistics across training seeds (paper Table III) and annotation cost (paper Table I).
// The study file's views compute the same figures in plain SQL (results/schema.cc, v2); this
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
// DESIGN §2). A hybrid variant annotates 6 classes (2 coarse polygons + 4 box classes).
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
