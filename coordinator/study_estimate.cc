// Jobs per kind and CPU hours of a planned study.
#include "coordinator/study_estimate.h"

#include <algorithm>
#include <cstdio>
#include <queue>
#include <unordered_map>
#include <sstream>

#include "coordinator/scheduler.h"
#include "coordinator/study_plan.h"

namespace vabs::coordinator {
namespace {

// Adds the jobs of `plan` to `by_kind`, in first-seen kind order.
void Accumulate(const std::vector<proto::JobSpec>& plan, const std::map<std::string, Rate>& measured,
                std::vector<KindEstimate>* by_kind, bool at_max) {
  const std::vector<JobWork> work = WorkOfPlan(plan);
  for (const JobWork& w : work) {
    auto it = std::find_if(by_kind->begin(), by_kind->end(),
                           [&](const KindEstimate& k) { return k.kind == w.kind; });
    if (it == by_kind->end()) {
      KindEstimate k;
      k.kind = w.kind;
      k.unit = w.unit;
      auto m = measured.find(w.kind);
      k.rate = m != measured.end() ? m->second : StaticRate(w.kind);
      by_kind->push_back(k);
      it = by_kind->end() - 1;
    }
    const double hours = w.units * it->rate.seconds_per_unit / 3600.0;
    if (at_max) {
      ++it->jobs_at_max_seeds;
      it->cpu_hours_at_max_seeds += hours;
    } else {
      ++it->jobs;
      it->units += w.units;
      it->cpu_hours += hours;
    }
  }
}

// "12,345"
std::string Thousands(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.0f", v);
  std::string s = buf, out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (i > 0 && (s.size() - i) % 3 == 0 && s[i - 1] != '-') out += ',';
    out += s[i];
  }
  return out;
}

// For each job of a plan, the jobs that read its output.
std::vector<std::vector<uint32_t>> Dependents(const std::vector<proto::JobSpec>& jobs) {
  std::unordered_map<std::string, uint32_t> index;
  std::vector<std::vector<uint32_t>> dependents(jobs.size());
  for (uint32_t i = 0; i < jobs.size(); ++i) {
    index.emplace(jobs[i].key(), i);
    for (const auto& in : jobs[i].input_keys()) {
      auto it = index.find(in);
      if (it != index.end()) dependents[it->second].push_back(i);
    }
  }
  return dependents;
}

}  // namespace

double SimulateMakespan(const std::vector<proto::JobSpec>& jobs,
                        const std::vector<double>& seconds, int workers, bool critical_path) {
  const auto dependents = Dependents(jobs);
  std::vector<int> waiting(jobs.size(), 0);
  for (const auto& ds : dependents) {
    for (uint32_t d : ds) ++waiting[d];
  }
  ReadyQueue ready;  // the coordinator's queue; equal priorities (FIFO) keep plan order
  if (critical_path) {
    ready.SetPriorities(RemainingPathSeconds(
        seconds, [&](size_t i) -> const std::vector<uint32_t>& { return dependents[i]; }));
  }
  for (uint32_t i = 0; i < jobs.size(); ++i) {
    if (waiting[i] == 0) ready.push_back(i);
  }
  // (finish time, job) of the running jobs, earliest first.
  using Running = std::pair<double, uint32_t>;
  std::priority_queue<Running, std::vector<Running>, std::greater<>> running;
  double now = 0.0;
  int idle = std::max(1, workers);
  while (!ready.empty() || !running.empty()) {
    while (idle > 0 && !ready.empty()) {
      const uint32_t i = ready.front();
      ready.pop_front();
      running.emplace(now + seconds[i], i);
      --idle;
    }
    const auto [t, done] = running.top();
    running.pop();
    now = t;
    ++idle;
    for (uint32_t d : dependents[done]) {
      if (--waiting[d] == 0) ready.push_back(d);
    }
  }
  return now;
}

PlanEstimate EstimatePlan(const proto::StudySpec& spec, const std::map<std::string, Rate>& measured,
                          int workers, int threads,
                          const std::vector<std::string>& measured_configurations) {
  PlanEstimate plan;
  plan.threads = std::max(1, threads);
  plan.study = spec.name();
  plan.synthetic = spec.has_synthetic();
  plan.adaptive_seeds = spec.has_seeds();
  proto::StudySpec real = spec;
  real.clear_synthetic();
  const std::vector<proto::JobSpec> jobs = PlanStudy(real);
  Accumulate(jobs, measured, &plan.kinds, false);
  plan.configurations = PolicyConfigurations(jobs);
  if (measured.count("train_policy") > 0 && !measured_configurations.empty()) {
    for (const std::string& c : plan.configurations) {
      if (std::find(measured_configurations.begin(), measured_configurations.end(), c) !=
          measured_configurations.end()) {
        continue;
      }
      std::string from;
      for (const auto& m : measured_configurations) from += (from.empty() ? "" : ", ") + m;
      plan.warnings.push_back("--from measured policies of " + from + "; this study trains " + c +
                              ": its rate is scaled by pixels and backbone, an estimate; a short "
                              "run of " + c + " measures it");
    }
  }
  for (const auto& k : plan.kinds) {
    if (k.kind != "train_policy") continue;
    plan.gpu_days_policy_training = k.units * kFlopsPerSmallSample / kAssumedGpuFlops / 86400.0;
  }
  if (plan.adaptive_seeds) {
    // The same study with every variant at seeds.max.
    proto::StudySpec grown = real;
    uint64_t next = 1;
    for (uint64_t s : grown.training_seeds()) next = std::max(next, s + 1);
    if (grown.training_seeds().empty()) {
      for (int i = 0; i < spec.seeds().min(); ++i) grown.add_training_seeds(next++);
    }
    while (grown.training_seeds_size() < spec.seeds().max()) grown.add_training_seeds(next++);
    Accumulate(PlanStudy(grown), measured, &plan.kinds, true);
  }
  // DAG order of the kinds (test kinds after).
  static const std::vector<std::string> kOrder = {"collect", "train_perception", "abstract",
                                                  "train_policy", "evaluate"};
  auto rank = [](const std::string& kind) {
    return std::find(kOrder.begin(), kOrder.end(), kind) - kOrder.begin();
  };
  std::stable_sort(plan.kinds.begin(), plan.kinds.end(),
                   [&](const KindEstimate& a, const KindEstimate& b) {
                     return rank(a.kind) < rank(b.kind);
                   });
  for (auto& k : plan.kinds) {
    if (!plan.adaptive_seeds) {
      k.jobs_at_max_seeds = k.jobs;
      k.cpu_hours_at_max_seeds = k.cpu_hours;
    }
    plan.jobs += k.jobs;
    plan.cpu_hours += k.cpu_hours;
    plan.jobs_at_max_seeds += k.jobs_at_max_seeds;
    plan.cpu_hours_at_max_seeds += k.cpu_hours_at_max_seeds;
  }
  // With T threads per worker a job runs ThreadSpeedup(T) times faster on T cores.
  const double speedup = ThreadSpeedup(plan.threads);
  if (plan.threads > 1) {
    const double core_factor = plan.threads / speedup;
    for (auto& k : plan.kinds) {
      k.cpu_hours *= core_factor;
      k.cpu_hours_at_max_seeds *= core_factor;
    }
    plan.cpu_hours *= core_factor;
    plan.cpu_hours_at_max_seeds *= core_factor;
  }
  if (workers > 0) {
    std::vector<double> seconds;
    for (const JobWork& w : WorkOfPlan(jobs)) {
      auto m = measured.find(w.kind);
      seconds.push_back(w.units *
                        (m != measured.end() ? m->second : StaticRate(w.kind)).seconds_per_unit /
                        speedup);
    }
    ScheduleEstimate s;
    s.workers = workers;
    const auto dependents = Dependents(jobs);
    const std::vector<double> remaining = RemainingPathSeconds(
        seconds, [&](size_t i) -> const std::vector<uint32_t>& { return dependents[i]; });
    for (double r : remaining) s.critical_path_h = std::max(s.critical_path_h, r / 3600.0);
    s.lower_bound_h = std::max(plan.cpu_hours / plan.threads / workers, s.critical_path_h);
    s.makespan_h = SimulateMakespan(jobs, seconds, workers, true) / 3600.0;
    s.fifo_makespan_h = SimulateMakespan(jobs, seconds, workers, false) / 3600.0;
    plan.schedule = s;
  }
  return plan;
}

std::string FormatPlanEstimate(const PlanEstimate& plan) {
  std::ostringstream out;
  char line[512];
  out << "study " << plan.study << ": " << plan.jobs << " jobs";
  if (plan.synthetic) out << " (the spec runs synthetic test kinds; estimated here as real kinds)";
  out << "\n";
  std::snprintf(line, sizeof line, "  %-17s %6s %16s %-13s %12s %10s  %s\n", "kind", "jobs",
                "units", "unit", "s / unit", "CPU hours", "rate");
  out << line;
  for (const auto& k : plan.kinds) {
    std::snprintf(line, sizeof line, "  %-17s %6lld %16s %-13s %12.3g %10.2f  %s\n",
                  k.kind.c_str(), static_cast<long long>(k.jobs), Thousands(k.units).c_str(),
                  k.unit.c_str(), k.rate.seconds_per_unit, k.cpu_hours, k.rate.source.c_str());
    out << line;
  }
  std::snprintf(line, sizeof line, "  %-17s %6lld %16s %-13s %12s %10.2f\n", "total",
                static_cast<long long>(plan.jobs), "", "", "", plan.cpu_hours);
  out << line;
  if (plan.adaptive_seeds) {
    std::snprintf(line, sizeof line,
                  "  with adaptive seeds grown to seeds.max in every variant: %lld jobs, %.2f "
                  "CPU hours\n",
                  static_cast<long long>(plan.jobs_at_max_seeds), plan.cpu_hours_at_max_seeds);
    out << line;
  }
  if (plan.schedule) {
    const ScheduleEstimate& s = *plan.schedule;
    std::snprintf(line, sizeof line,
                  "  on %d workers of %d thread%s: makespan %.2f h by critical path (plan order "
                  "%.2f h), lower bound %.2f h (critical path %.2f h)\n",
                  s.workers, plan.threads, plan.threads == 1 ? "" : "s", s.makespan_h,
                  s.fifo_makespan_h, s.lower_bound_h, s.critical_path_h);
    out << line;
  }
  std::string configs;
  for (const auto& c : plan.configurations) configs += (configs.empty() ? "" : ", ") + c;
  if (!configs.empty()) out << "  policies: " << configs << "\n";
  if (plan.cpu_hours > 24 * 365 / 12.0) {
    std::snprintf(line, sizeof line, "  = %.1f CPU-years (%.0f CPU-days)\n",
                  plan.cpu_hours / (24 * 365), plan.cpu_hours / 24);
    out << line;
  }
  if (plan.gpu_days_policy_training > 0) {
    std::snprintf(line, sizeof line,
                  "  GPU, not measured (no GPU here): assuming %.0f TFLOP/s sustained, training "
                  "the policies takes about %.2f GPU-days on one GPU (%.2g GFLOP per unit, one "
                  "resnet_small sample at 100x44); collection, rendering and evaluation stay CPU "
                  "work\n",
                  kAssumedGpuFlops / 1e12, plan.gpu_days_policy_training,
                  kFlopsPerSmallSample / 1e9);
    out << line;
  }
  // A one-machine user: two cores, one thread each.
  if (plan.cpu_hours / 2 > 24) {
    std::snprintf(line, sizeof line,
                  "  on one 2-core machine this is %.0f days: run studies/quick.textproto "
                  "(about 20 minutes) or cut routes, seeds, iterations and resolution\n",
                  plan.cpu_hours / 2 / 24);
    out << line;
  }
  for (const auto& w : plan.warnings) out << "  warning: " << w << "\n";
  return out.str();
}

nlohmann::json PlanEstimateJson(const PlanEstimate& plan) {
  nlohmann::json kinds = nlohmann::json::array();
  for (const auto& k : plan.kinds) {
    kinds.push_back({{"kind", k.kind},
                     {"jobs", k.jobs},
                     {"unit", k.unit},
                     {"units", k.units},
                     {"seconds_per_unit", k.rate.seconds_per_unit},
                     {"rate_source", k.rate.source},
                     {"measured", k.rate.measured},
                     {"cpu_hours", k.cpu_hours},
                     {"jobs_at_max_seeds", k.jobs_at_max_seeds},
                     {"cpu_hours_at_max_seeds", k.cpu_hours_at_max_seeds}});
  }
  nlohmann::json schedule = nullptr;
  if (plan.schedule) {
    schedule = {{"workers", plan.schedule->workers},
                {"makespan_h", plan.schedule->makespan_h},
                {"fifo_makespan_h", plan.schedule->fifo_makespan_h},
                {"lower_bound_h", plan.schedule->lower_bound_h},
                {"critical_path_h", plan.schedule->critical_path_h}};
  }
  return {{"study", plan.study},
          {"schedule", schedule},
          {"threads", plan.threads},
          {"configurations", plan.configurations},
          {"warnings", plan.warnings},
          {"gpu_days_policy_training_estimate", plan.gpu_days_policy_training},
          {"assumed_gpu_flops", kAssumedGpuFlops},
          {"synthetic", plan.synthetic},
          {"adaptive_seeds", plan.adaptive_seeds},
          {"kinds", kinds},
          {"jobs", plan.jobs},
          {"cpu_hours", plan.cpu_hours},
          {"jobs_at_max_seeds", plan.jobs_at_max_seeds},
          {"cpu_hours_at_max_seeds", plan.cpu_hours_at_max_seeds}};
}

}  // namespace vabs::coordinator
