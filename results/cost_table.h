// `vabs cost STUDY`: the paper's Table I (annotation cost) for the variants of a study spec,
// beside the paper's own five reference rows. No database: the spec alone decides the cost.
#pragma once

#include "results/report.h"
#include "shared/proto/study.pb.h"
#include "shared/status.h"

namespace vabs::results {

// The hours the paper prints in Table I for its five rows (PaperTableI() order): 14 × 6400
// fine, 6 × 6400, 6 × 1600, 6 × 400, Hybrid 6 × 1600 coarse.
inline constexpr double kPaperTableIPrintedHours[5] = {7500, 3200, 800, 200, 50};

// Two tables: "cost" (one row per variant of `spec`, in spec order) and "cost_paper" (the
// paper's rows by our formula and as printed). `source` names the spec in errors.
// InvalidArgument naming the variant if one has no abstraction or a standard one no classes.
Result<Report> BuildCostReport(const proto::StudySpec& spec, const std::string& source);

}  // namespace vabs::results
