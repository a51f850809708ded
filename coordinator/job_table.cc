// The job table (job_table.h): job states, retries, blocked dependents and priorities.
#include "coordinator/job_table.h"

#include <algorithm>

#include "coordinator/adaptive_seeds.h"
#include "shared/log.h"
#include "shared/status.h"

namespace vabs::coordinator {

JobTable::JobTable(int max_attempts, AdaptiveSeeds* adaptive)
    : max_attempts_(max_attempts > 0 ? max_attempts : 3), adaptive_(adaptive) {}

uint8_t JobTable::StageOf(const std::string& name) {
  auto it = std::find(stage_names_.begin(), stage_names_.end(), name);
  if (it != stage_names_.end()) return static_cast<uint8_t>(it - stage_names_.begin());
  stage_names_.push_back(name);
  stage_counts_.emplace_back();
  stage_cost_.emplace_back();
  return static_cast<uint8_t>(stage_names_.size() - 1);
}

uint32_t JobTable::AddPlanned(const proto::JobSpec& spec, double cost_s) {
  VABS_CHECK(building_ && jobs_.size() < jobs_.capacity());
  const uint32_t i = static_cast<uint32_t>(jobs_.size());
  Job& job = jobs_.emplace_back();
  job.key = spec.key();
  job.seed = spec.seed();
  job.cost_s = cost_s;
  job.kind = spec.kind();
  job.stage = StageOf(spec.labels().stage());
  if (adaptive_) adaptive_->Track(i, spec.labels(), false);
  for (const auto& input : spec.input_keys()) {
    auto in = index_.find(input);
    VABS_CHECK(in != index_.end());  // plans list inputs before dependents
    job.inputs.push_back(in->second);
    jobs_[in->second].dependents.push_back(i);
  }
  index_.emplace(job.key, i);
  return i;
}

std::optional<uint32_t> JobTable::Find(std::string_view key) const {
  auto it = index_.find(key);
  if (it == index_.end()) return std::nullopt;
  return it->second;
}

void JobTable::Restore(uint32_t i, const results::StoredJob& row) {
  Job& job = jobs_[i];
  job.id = row.id;
  job.state = row.state;
  job.attempts = row.attempts;
  job.failures = row.failures;
}

void JobTable::MarkImported(uint32_t i) {
  jobs_[i].state = results::JobState::kDone;
  ++imported_;
}

void JobTable::FinishBuilding(Actions* out) {
  for (uint32_t i = 0; i < jobs_.size(); ++i) {
    Job& job = jobs_[i];
    job.waiting_inputs = 0;
    for (uint32_t in : job.inputs) {
      if (jobs_[in].state != results::JobState::kDone) ++job.waiting_inputs;
      if (jobs_[in].state == results::JobState::kFailed &&
          job.state == results::JobState::kPending) {
        Block(i, in, out);
        job.state = results::JobState::kFailed;  // counts are built below
      }
    }
    if (job.state == results::JobState::kPending && job.waiting_inputs == 0) ready_.push_back(i);
  }
  for (const auto& job : jobs_) Count(job, +1);
  if (adaptive_) {
    for (uint32_t i = 0; i < jobs_.size(); ++i) {
      if (jobs_[i].state == results::JobState::kDone ||
          jobs_[i].state == results::JobState::kFailed) {
        adaptive_->Ended(i);
      }
    }
  }
  UpdatePriorities();
  building_ = false;
  index_ = {};
}

bool JobTable::HasReady() {
  while (!ready_.empty() && jobs_[ready_.front()].state != results::JobState::kPending)
    ready_.pop_front();
  return !ready_.empty();
}

uint32_t JobTable::PopReady() {
  const uint32_t i = ready_.front();
  ready_.pop_front();
  return i;
}

int JobTable::Start(uint32_t i) {
  const int attempt = ++jobs_[i].attempts;
  SetState(i, results::JobState::kRunning);
  return attempt;
}

void JobTable::Complete(uint32_t i, double wall_s) {
  Job& job = jobs_[i];
  SetState(i, results::JobState::kDone);
  // Calibrate the stage's estimates by what its jobs took; re-rank at 1, 2, 4, 8, ... jobs.
  StageCost& c = stage_cost_[job.stage];
  c.measured_s += wall_s;
  c.estimated_s += job.cost_s;
  ++c.n;
  if ((c.n & (c.n - 1)) == 0) UpdatePriorities();
  for (uint32_t d : job.dependents) {
    if (--jobs_[d].waiting_inputs == 0 && jobs_[d].state == results::JobState::kPending) {
      ready_.push_back(d);
    }
  }
}

void JobTable::FailAttempt(uint32_t i, const results::Attempt& attempt, results::AttemptEnd end,
                           const std::string& error, bool deterministic, Actions* out) {
  Job& job = jobs_[i];
  const bool counted = end == results::AttemptEnd::kFailed || end == results::AttemptEnd::kLost;
  if (counted) ++job.failures;
  const bool final = deterministic || job.failures >= max_attempts_;
  const std::string message =
      final && !deterministic && counted
          ? error + " (gave up after " + std::to_string(job.failures) + " failed attempts)"
          : error;
  out->writes.push_back(EndAttemptWrite{job.id, job.key, attempt, end, message, final});
  if (!final) {
    SetState(i, results::JobState::kPending);
    ready_.push_front(i);
    return;
  }
  VABS_LOG(Warning) << "job " << job.key.substr(0, 12) << " (" << stage_names_[job.stage]
                    << ") failed: " << message;
  SetState(i, results::JobState::kFailed);
  BlockDependents(i, out);
}

void JobTable::BlockDependents(uint32_t failed, Actions* out) {
  std::vector<uint32_t> stack = {failed};
  while (!stack.empty()) {
    const uint32_t f = stack.back();
    stack.pop_back();
    for (uint32_t d : jobs_[f].dependents) {
      if (jobs_[d].state != results::JobState::kPending) continue;
      Block(d, f, out);
      SetState(d, results::JobState::kFailed);
      stack.push_back(d);
    }
  }
}

void JobTable::Block(uint32_t i, uint32_t input, Actions* out) {
  out->writes.push_back(
      MarkBlockedWrite{jobs_[i].id, "blocked: input " + jobs_[input].key.substr(0, 12) + " (" +
                                        stage_names_[jobs_[input].stage] + ") failed"});
}

uint32_t JobTable::AddGrown(const proto::JobSpec& spec, const results::StoredJob& row,
                            double cost_s) {
  const uint32_t i = static_cast<uint32_t>(jobs_.size());
  Job job;
  job.id = row.id;
  job.key = spec.key();
  job.seed = spec.seed();
  job.kind = spec.kind();
  job.state = row.state;
  job.attempts = row.attempts;
  job.failures = row.failures;
  job.cost_s = cost_s;
  job.stage = StageOf(spec.labels().stage());
  // Inputs: the variant's abstraction (planned at the start) or a job added just now.
  for (const auto& input : spec.input_keys()) {
    for (uint32_t j = static_cast<uint32_t>(jobs_.size()); j-- > 0;) {
      if (jobs_[j].key != input) continue;
      job.inputs.push_back(j);
      jobs_[j].dependents.push_back(i);
      if (jobs_[j].state != results::JobState::kDone) ++job.waiting_inputs;
      break;
    }
  }
  jobs_.push_back(std::move(job));
  Count(jobs_[i], +1);
  if (adaptive_) adaptive_->Track(i, spec.labels(), jobs_[i].state == results::JobState::kDone);
  if (jobs_[i].state == results::JobState::kPending && jobs_[i].waiting_inputs == 0)
    ready_.push_back(i);
  return i;
}

void JobTable::UpdatePriorities() {
  std::vector<double> cost(jobs_.size());
  for (size_t i = 0; i < jobs_.size(); ++i) {
    const StageCost& c = stage_cost_[jobs_[i].stage];
    if (c.n == 0) {
      cost[i] = jobs_[i].cost_s;
    } else if (c.estimated_s > 0) {
      cost[i] = jobs_[i].cost_s * c.measured_s / c.estimated_s;
    } else {
      cost[i] = c.measured_s / static_cast<double>(c.n);
    }
  }
  ready_.SetPriorities(RemainingPathSeconds(
      cost, [this](size_t i) -> const std::vector<uint32_t>& { return jobs_[i].dependents; }));
}

void JobTable::SetState(uint32_t i, results::JobState state) {
  Count(jobs_[i], -1);
  jobs_[i].state = state;
  Count(jobs_[i], +1);
  if (adaptive_ && (state == results::JobState::kDone || state == results::JobState::kFailed))
    adaptive_->Ended(i);
}

void JobTable::Count(const Job& job, int delta) {
  for (StateCounts* c : {&counts_, &stage_counts_[job.stage]}) {
    switch (job.state) {
      case results::JobState::kPending:
        c->pending += delta;
        break;
      case results::JobState::kRunning:
        c->running += delta;
        break;
      case results::JobState::kDone:
        c->done += delta;
        break;
      case results::JobState::kFailed:
        c->failed += delta;
        break;
    }
  }
}

}  // namespace vabs::coordinator
