// Where a study stands, for people: the text of `vabs status` and of the end-of-run summary.
#include "coordinator/study_status.h"

#include <algorithm>
#include <cstdio>
#include <sstream>

#include "coordinator/study_plan.h"
#include "results/db.h"
#include "results/progress.h"
#include "results/schedule.h"

namespace vabs::coordinator {

std::string FormatSeconds(double s) {
  if (s < 0) return "?";
  char buf[32];
  if (s < 60)
    std::snprintf(buf, sizeof(buf), "%.0fs", s);
  else if (s < 3600)
    std::snprintf(buf, sizeof(buf), "%dm%02ds", int(s) / 60, int(s) % 60);
  else
    std::snprintf(buf, sizeof(buf), "%dh%02dm", int(s) / 3600, (int(s) / 60) % 60);
  return buf;
}

std::string FormatRunningJob(const nlohmann::json& job) {
  auto text = [&job](const char* field) {
    return job.contains(field) && job[field].is_string() ? job[field].get<std::string>() : "";
  };
  auto number = [&job](const char* field) {
    return job.contains(field) && job[field].is_number() ? job[field].get<double>() : 0.0;
  };
  std::string out = text("stage");
  if (out.empty()) out = "job " + text("key").substr(0, 12);
  if (!text("variant").empty()) out += " " + text("variant");
  if (job.contains("training_seed") && job["training_seed"].is_number()) {
    out += " s" + std::to_string(job["training_seed"].get<int64_t>());
  }
  if (!job.value("started", true)) return out + " (queued on its worker, not started)";
  if (!job.contains("step") || !job["step"].is_number()) return out + " (no progress yet)";
  const int64_t step = job["step"].get<int64_t>();
  const int64_t total = job.value("total_steps", int64_t{0});
  out += " " + std::to_string(step) + "/" + std::to_string(total);
  char buf[64];
  if (const double loss = number("loss"); loss != 0) {
    std::snprintf(buf, sizeof(buf), " loss %.3g", loss);
    out += buf;
  }
  if (const double rate = number("samples_per_s"); rate > 0) {
    std::snprintf(buf, sizeof(buf), " %.0f samples/s", rate);
    out += buf;
  }
  // Kinds without an estimate report 0; a finished count needs none.
  if (const double eta = number("eta_s"); eta > 0) out += " ETA " + FormatSeconds(eta);
  return out;
}

namespace {

// The study's heading, then a line per stage (in DAG order, then any others: benchmarks,
// tests) with its jobs per state, and the totals.
void AppendStageCounts(std::ostringstream& out, const nlohmann::json& s) {
  char line[256];
  out << "study " << s["name"].get<std::string>() << " ("
      << (s["finished"].get<bool>() ? "finished " + s["finished_at"].get<std::string>()
                                    : std::string("not finished"))
      << ")\n";
  std::snprintf(line, sizeof(line), "  %-20s %8s %8s %8s %8s\n", "stage", "pending", "running",
                "done", "failed");
  out << line;
  std::vector<std::string> order;
  for (const auto& stage : StageNames()) {
    if (s["stages"].contains(stage)) order.push_back(stage);
  }
  for (const auto& [stage, c] : s["stages"].items()) {
    if (std::find(order.begin(), order.end(), stage) == order.end()) order.push_back(stage);
  }
  for (const auto& stage : order) {
    const auto& c = s["stages"][stage];
    std::snprintf(line, sizeof(line), "  %-20s %8lld %8lld %8lld %8lld\n", stage.c_str(),
                  static_cast<long long>(c["pending"].get<int64_t>()),
                  static_cast<long long>(c["running"].get<int64_t>()),
                  static_cast<long long>(c["done"].get<int64_t>()),
                  static_cast<long long>(c["failed"].get<int64_t>()));
    out << line;
  }
  const auto& j = s["jobs"];
  std::snprintf(line, sizeof(line), "  %-20s %8lld %8lld %8lld %8lld   (%lld attempts)\n",
                "total", static_cast<long long>(j["pending"].get<int64_t>()),
                static_cast<long long>(j["running"].get<int64_t>()),
                static_cast<long long>(j["done"].get<int64_t>()),
                static_cast<long long>(j["failed"].get<int64_t>()),
                static_cast<long long>(j["attempts"].get<int64_t>()));
  out << line;
}

// Makespan against its lower bound, once the study has finished.
void AppendSchedule(std::ostringstream& out, const nlohmann::json& s) {
  if (!s.contains("schedule") || s["schedule"].is_null()) return;
  const auto& m = s["schedule"];
  char line[256];
  std::snprintf(line, sizeof(line),
                "  makespan %.1f s, lower bound %.1f s (ratio %.3f; job time %.1f s on %d "
                "worker threads, critical path %.1f s)\n",
                m["makespan_s"].get<double>(), m["lower_bound_s"].get<double>(),
                m["ratio"].get<double>(), m["job_seconds"].get<double>(),
                m["worker_threads"].get<int>(), m["critical_path_s"].get<double>());
  out << line;
}

// The first 20 running (or queued) jobs with their progress, and how many more there are.
void AppendRunningJobs(std::ostringstream& out, const nlohmann::json& s) {
  const auto running = s.value("running", nlohmann::json::array());
  constexpr size_t kListed = 20;
  for (size_t i = 0; i < running.size() && i < kListed; ++i) {
    const auto& r = running[i];
    // A prefetched job is leased but waits behind its worker's running job.
    out << (r.value("started", true) ? "  running " : "  queued  ")
        << r["key"].get<std::string>().substr(0, 12) << " on "
        << (r["worker"].get<std::string>().empty() ? "?" : r["worker"].get<std::string>()) << ": "
        << FormatRunningJob(r);
    if (r["age_s"].is_number()) {
      out << " (updated " << FormatSeconds(std::max(0.0, r["age_s"].get<double>())) << " ago)";
    }
    out << "\n";
  }
  if (running.size() > kListed) {
    out << "  ... and " << running.size() - kListed << " more running jobs\n";
  }
}

// The failed jobs listed, how to list the rest from the file, and how to run them again.
void AppendFailures(std::ostringstream& out, const nlohmann::json& s,
                    const nlohmann::json& status) {
  for (const auto& f : s["failures"]) {
    out << "  failed " << f["key"].get<std::string>().substr(0, 12) << " ("
        << f["stage"].get<std::string>() << "): " << f["error"].get<std::string>() << "\n";
  }
  const int64_t more =
      s.value("failures_total", int64_t{0}) - static_cast<int64_t>(s["failures"].size());
  if (more > 0) {
    out << "  ... and " << more << " more failed jobs; list them all: sqlite3 "
        << status["db"].get<std::string>()
        << " \"SELECT key, stage, error FROM jobs WHERE state = 'failed'\"\n";
  }
  if (s.value("failures_total", int64_t{0}) > 0) {
    out << "  once the cause is fixed, vabs retry " << status["db"].get<std::string>()
        << " runs the failed jobs again\n";
  }
}

// Jobs that went on from a checkpoint of an earlier attempt.
void AppendResumed(std::ostringstream& out, const nlohmann::json& s) {
  for (const auto& r : s.value("resumed", nlohmann::json::array())) {
    out << "  resumed " << r["key"].get<std::string>().substr(0, 12) << " ("
        << r["stage"].get<std::string>() << "): from its checkpoint at step "
        << r["resumed_from"].get<int64_t>() << "\n";
  }
}

// Who serves the file; "running" rows in a file nobody serves are leftovers of a stopped
// coordinator.
void AppendCoordinator(std::ostringstream& out, const nlohmann::json& status) {
  if (!status.contains("coordinator")) return;
  const auto& c = status["coordinator"];
  int64_t running = 0;
  for (const auto& s : status["studies"]) running += s["jobs"]["running"].get<int64_t>();
  if (c["running"].get<bool>()) {
    out << "coordinator: running"
        << (c["pid"].is_null() ? std::string()
                               : " (pid " + std::to_string(c["pid"].get<int64_t>()) + ")")
        << ", holds " << c["lock_file"].get<std::string>() << "\n";
  } else if (running > 0) {
    out << "coordinator: none holds this file (no lock on " << c["lock_file"].get<std::string>()
        << "); the " << running
        << " jobs shown running were left by a coordinator that stopped and no one is running "
           "them: `vabs local` or `vabs coordinator` on this file resumes the study and "
           "requeues them\n";
  }
}

}  // namespace

std::string FormatStudyStatus(const nlohmann::json& status) {
  std::ostringstream out;
  for (const auto& s : status["studies"]) {
    AppendStageCounts(out, s);
    AppendSchedule(out, s);
    AppendRunningJobs(out, s);
    AppendFailures(out, s, status);
    AppendResumed(out, s);
  }
  AppendCoordinator(out, status);
  if (!status["protocol_events"].empty()) {
    out << "refused input on the coordinator socket:";
    for (const auto& [kind, n] : status["protocol_events"].items()) out << " " << kind << "=" << n;
    out << "\n";
  }
  return out.str();
}

}  // namespace vabs::coordinator
