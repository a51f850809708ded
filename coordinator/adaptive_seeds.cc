// Adaptive training seeds: the decision rule, and the bookkeeping the coordinator feeds.
#include "coordinator/adaptive_seeds.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <tuple>

#include "coordinator/study_plan.h"
#include "results/db.h"
#include "results/study_queries.h"
#include "results/statistics.h"
#include "shared/log.h"

namespace vabs::coordinator {

SeedDecision DecideSeeds(const proto::StudySpec& spec, const std::string& variant,
                         const std::vector<SeedCell>& cells, int planned, int added) {
  SeedDecision d;
  d.variant = variant;
  d.target = spec.seeds().ci95_below();
  if (cells.empty()) return d;  // nothing finished (failed jobs): more seeds would not help
  // The widest cell; a cell with one finished seed has no interval and counts as widest.
  bool undefined = false;
  std::optional<double> widest_std;
  for (const SeedCell& cell : cells) {
    const results::Summary s = results::Summarize(cell.success);
    d.seeds_finished = std::max(d.seeds_finished, s.n);
    if (!s.ci95) {
      if (!undefined) d.widest = cell;
      undefined = true;
      d.ci95.reset();
      continue;
    }
    if (!undefined && (!d.ci95 || *s.ci95 > *d.ci95)) {
      d.ci95 = s.ci95;
      widest_std = s.std;
      d.widest = cell;
    }
  }
  if (d.ci95 && *d.ci95 <= d.target) return d;
  const int max = spec.seeds().max();
  char ci[32] = "undefined", spread[48] = "";
  if (d.ci95) std::snprintf(ci, sizeof ci, "%.1f", *d.ci95);
  if (widest_std) std::snprintf(spread, sizeof spread, ", std %.1f", *widest_std);
  char what[256];
  std::snprintf(what, sizeof what, "CI %s > %.1f (%s %s %s, %zu seeds%s)", ci, d.target,
                d.widest.town.c_str(), d.widest.weather_split.c_str(), d.widest.density.c_str(),
                d.widest.success.size(), spread);
  if (planned >= max) {
    d.messages.push_back(variant + ": " + what + ", but seeds.max " + std::to_string(max) +
                         " is reached");
    return d;
  }
  // Seeds the widest cell needs at its spread: t(0.975, n - 1) * std / sqrt(n) <= target.
  int needed = planned + 1;
  if (widest_std && *widest_std > 0) {
    for (needed = 2; needed < results::kMaxSeedsNeeded; ++needed) {
      if (results::StudentT975(needed - 1) * *widest_std / std::sqrt(needed) <= d.target) break;
    }
  }
  const int add = std::clamp(needed - planned, 1, max - planned);
  for (int k = 1; k <= add; ++k) {
    const uint64_t seed = AddedTrainingSeed(spec, added + k);
    d.seeds.push_back(seed);
    d.messages.push_back("added seed " + std::to_string(seed) + " to " + variant + ": " + what +
                         "; about " + std::to_string(needed) + " seeds needed, seeds.max " +
                         std::to_string(max));
  }
  return d;
}

AdaptiveSeeds::AdaptiveSeeds(proto::StudySpec spec, const std::vector<proto::JobSpec>& plan)
    : spec_(std::move(spec)) {
  const int planned = static_cast<int>(TrainingSeeds(spec_).size());
  for (const auto& v : spec_.variant()) {
    VariantState& s = variants_[v.name()];
    s.policy_input = PolicyInputKey(plan, v.name());
    s.planned = planned;
  }
}

Result<std::vector<proto::JobSpec>> AdaptiveSeeds::Resume(results::Db& db, int64_t study_id) {
  VABS_ASSIGN_OR_RETURN(std::vector<results::SeedDecisionRow> decisions,
                        results::LoadSeedDecisions(db, study_id));
  std::vector<proto::JobSpec> jobs;
  for (const results::SeedDecisionRow& d : decisions) {
    auto it = variants_.find(d.variant);
    if (it == variants_.end() || it->second.policy_input.empty()) {
      return Status::Corruption(db.path() + ": seed_decisions names variant \"" + d.variant +
                                "\", which this study's spec does not have");
    }
    for (auto& job : PlanSeed(spec_, it->first, d.training_seed, it->second.policy_input)) {
      jobs.push_back(std::move(job));
    }
    ++it->second.planned;
    ++it->second.added;
  }
  return jobs;
}

void AdaptiveSeeds::Track(uint32_t index, const proto::JobLabels& labels, bool ended) {
  if (labels.stage() != "evaluate" || ended) return;
  auto it = variants_.find(labels.variant());
  if (it == variants_.end()) return;
  evaluations_[index] = labels.variant();
  ++it->second.outstanding;
}

void AdaptiveSeeds::Ended(uint32_t index) {
  auto it = evaluations_.find(index);
  if (it == evaluations_.end()) return;
  --variants_[it->second].outstanding;
  evaluations_.erase(it);
}

bool AdaptiveSeeds::WantsDecision() const {
  for (const auto& [name, state] : variants_) {
    if (state.outstanding == 0 && !state.settled && !state.policy_input.empty()) return true;
  }
  return false;
}

Result<std::vector<proto::JobSpec>> AdaptiveSeeds::Grow(results::Db& db, int64_t study_id,
                                                        const std::string& now) {
  std::vector<proto::JobSpec> jobs;
  for (auto& [name, state] : variants_) {
    if (state.outstanding > 0 || state.settled || state.policy_input.empty()) continue;
    std::map<std::tuple<std::string, std::string, std::string>, SeedCell> cells;
    VABS_ASSIGN_OR_RETURN(std::vector<results::SeedRate> rates,
                          results::ReadSeedRates(db, name));
    for (const results::SeedRate& r : rates) {
      SeedCell& cell = cells[{r.town, r.weather_split, r.density}];
      cell.town = r.town;
      cell.weather_split = r.weather_split;
      cell.density = r.density;
      cell.success.push_back(r.success);
    }
    std::vector<SeedCell> list;
    for (auto& [key, cell] : cells) list.push_back(std::move(cell));
    const SeedDecision d = DecideSeeds(spec_, name, list, state.planned, state.added);
    for (const auto& m : d.messages) VABS_LOG(Info) << "adaptive seeds: " << m;
    if (d.seeds.empty()) {
      state.settled = true;
      continue;
    }
    for (size_t k = 0; k < d.seeds.size(); ++k) {
      const results::SeedDecisionRow row{name,
                                         d.seeds[k],
                                         d.ci95,
                                         d.target,
                                         d.widest.town,
                                         d.widest.weather_split,
                                         d.widest.density,
                                         d.seeds_finished,
                                         now,
                                         d.messages[k]};
      VABS_RETURN_IF_ERROR(results::InsertSeedDecision(db, study_id, row));
      for (auto& job : PlanSeed(spec_, name, d.seeds[k], state.policy_input)) {
        jobs.push_back(std::move(job));
      }
      ++state.planned;
      ++state.added;
    }
  }
  return jobs;
}

}  // namespace vabs::coordinator
