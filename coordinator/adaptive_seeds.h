// Adaptive training seeds (`seeds { min max ci95_below }` in the study spec): once
// every evaluation of a variant's planned seeds has ended, the coordinator asks Decide whether
// the variant's success rate is known well enough — the 95 % interval half-width of every
// evaluated cell (town, weather split, density) at most ci95_below percentage points — and if
// not, adds training seeds (new train_policy + evaluate jobs) up to seeds.max. Each decision is
// recorded in the study file's seed_decisions table and logged.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "shared/proto/job.pb.h"
#include "shared/proto/study.pb.h"
#include "shared/status.h"

namespace vabs::results {
class Db;
}

namespace vabs::coordinator {

// The finished per-seed success rates (%) of one cell of a variant.
struct SeedCell {
  std::string town, weather_split, density;
  std::vector<double> success;
};

// What to do for one variant.
struct SeedDecision {
  std::string variant;
  std::vector<uint64_t> seeds;  // seeds to add, in order; empty: the variant is done
  std::optional<double> ci95;   // half-width of the widest cell (empty: < 2 finished seeds)
  double target = 0.0;
  SeedCell widest;              // the cell that decided it (values included)
  int seeds_finished = 0;
  std::vector<std::string> messages;  // one per added seed: "added seed 4 to hybrid: ..."
};

// Decides for `variant`, which has `planned` training seeds (the spec's plus `added` added
// ones), given its cells. Adds seeds when the widest interval is above the target (or
// undefined) and fewer than seeds.max are planned: as many as the widest cell's spread says
// are needed (n with t(0.975, n - 1) * std / sqrt(n) <= target), at least one, at most up to
// seeds.max. Seeds come from AddedTrainingSeed(spec, added + 1, ...): deterministic.
SeedDecision DecideSeeds(const proto::StudySpec& spec, const std::string& variant,
                         const std::vector<SeedCell>& cells, int planned, int added);

// The coordinator's bookkeeping for adaptive seeds, fed with job indices as jobs enter the
// DAG and end. Not thread safe (the coordinator's loop).
class AdaptiveSeeds {
 public:
  // `plan` is the study's initial plan (PlanStudy order).
  AdaptiveSeeds(proto::StudySpec spec, const std::vector<proto::JobSpec>& plan);

  // The jobs of the seeds this study's file says were added in an earlier run, so that a
  // restarted coordinator serves the same DAG. Call once, before Track.
  Result<std::vector<proto::JobSpec>> Resume(results::Db& db, int64_t study_id);

  // A job of the DAG, by its index in the coordinator; `ended` if it is done or failed.
  void Track(uint32_t index, const proto::JobLabels& labels, bool ended);
  // A tracked job ended (done, or failed / blocked). Ignored for jobs that are not evaluations.
  void Ended(uint32_t index);

  // True when some variant's evaluations have all ended and it has not been decided yet.
  bool WantsDecision() const;

  // Decides for every variant whose evaluations have all ended since the last call (reading
  // the episodes through `db`, inside the caller's transaction), records the decisions in
  // seed_decisions (`now` as decided_at) and returns the new jobs to add to the DAG.
  Result<std::vector<proto::JobSpec>> Grow(results::Db& db, int64_t study_id,
                                           const std::string& now);

 private:
  struct VariantState {
    std::string policy_input;  // the key its train_policy jobs read
    int planned = 0;           // training seeds planned, added ones included
    int added = 0;
    int outstanding = 0;       // evaluations not ended
    bool settled = false;      // decided that it needs no more seeds
  };
  proto::StudySpec spec_;
  std::map<std::string, VariantState> variants_;
  std::map<uint32_t, std::string> evaluations_;  // pending evaluate job index -> variant
};

}  // namespace vabs::coordinator
