// The dispatch benchmark. The coordinator runs as its own process (`vabs-coordinator
// --noop-jobs N`, the executable without libtorch, beside this one; `vabs coordinator` where
// it is missing) so that its peak RSS is its own; workers are `vabs worker` processes, or
// --simulated-workers K DEALER sockets on one thread of this process that answer every
// ASSIGN at once (to load the coordinator with many workers on two cores).
//
// The rate is the dispatch rate: jobs over the study's makespan, from the first job handed out
// to the last result stored. The coordinator's whole run also holds the wait for the worker
// processes to start (each loads libtorch: tenths of a second of CPU on two cores) and the
// linger after the study; it is reported beside it (wall_jobs_per_s).
#include "bench/bench_dispatch.h"

#include <stdlib.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "shared/subprocess.h"
#include "shared/textproto.h"
#include "shared/version.h"
#include "shared/wire.h"
#include "shared/command_line.h"

namespace vabs::bench {
namespace {

using Clock = std::chrono::steady_clock;

// The GNU parallel baseline's job count unless --parallel-jobs says otherwise.
constexpr int64_t kParallelDefaultCap = 1000;

// Starts `args` ("vabs" is this binary), stdout and stderr appended to files; -1 if it cannot.
pid_t Spawn(const std::vector<std::string>& args, const std::string& out, const std::string& err) {
  SpawnSpec spec;
  spec.exe = args[0] == "vabs" ? std::string(kSelfExe) : args[0];
  spec.argv = args;
  spec.stdout_path = out;
  spec.stderr_path = err;
  auto pid = vabs::Spawn(spec);
  return pid.ok() ? *pid : -1;
}

int Wait(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return ExitCodeOfWaitStatus(status);
}

// Waits for the worker processes only so long: `grace`, then SIGTERM, 5 s, then SIGKILL,
// saying so on stderr. A worker that never reached the coordinator must not hang the benchmark.
void WaitBounded(std::vector<pid_t> pids, std::chrono::milliseconds grace) {
  WaitWithGrace(pids, grace, std::chrono::milliseconds(5000),
                [](size_t, pid_t pid, int sig, std::chrono::milliseconds waited) {
                  std::fprintf(stderr,
                               "vabs bench dispatch: worker pid %d still running %lld ms after "
                               "the coordinator ended; sending %s\n",
                               static_cast<int>(pid), static_cast<long long>(waited.count()),
                               sig == SIGTERM ? "SIGTERM" : "SIGKILL");
                });
}

// K workers in one thread: READY, then a RESULT for every ASSIGN, until SHUTDOWN.
void RunSimulatedWorkers(const std::string& endpoint, int k) {
  zmq::context_t context(1);
  std::vector<zmq::socket_t> sockets;
  std::vector<zmq::pollitem_t> items;
  for (int i = 0; i < k; ++i) {
    sockets.emplace_back(context, zmq::socket_type::dealer);
    sockets.back().set(zmq::sockopt::linger, 0);
    sockets.back().connect(endpoint);
  }
  for (int i = 0; i < k; ++i) {
    proto::Envelope ready;
    ready.mutable_ready()->set_worker_id("sim-" + std::to_string(i));
    ready.mutable_ready()->add_capabilities("noop");
    ready.mutable_ready()->set_threads(1);
    ready.mutable_ready()->set_code_version(CodeVersion());
    sockets[i].send(zmq::buffer(EncodeEnvelope(ready)), zmq::send_flags::dontwait);
    items.push_back({sockets[i].handle(), 0, ZMQ_POLLIN, 0});
  }
  proto::Envelope hb;
  hb.mutable_heartbeat();
  const std::string hb_frame = EncodeEnvelope(hb);
  int open = k;
  auto next_hb = Clock::now() + std::chrono::seconds(1);
  std::vector<bool> done(k, false);
  while (open > 0) {
    zmq::poll(items.data(), items.size(), std::chrono::milliseconds(100));
    for (int i = 0; i < k; ++i) {
      if (done[i] || !(items[i].revents & ZMQ_POLLIN)) continue;
      zmq::message_t msg;
      while (!done[i] && sockets[i].recv(msg, zmq::recv_flags::dontwait)) {
        auto env = DecodeEnvelope(msg.to_string_view());
        if (!env.ok()) continue;
        if (env->has_shutdown() || env->has_reject()) {
          done[i] = true;
          --open;
        } else if (env->has_assign()) {
          proto::Envelope reply;
          auto* r = reply.mutable_result();
          r->set_lease_token(env->assign().lease_token());
          r->mutable_result()->set_key(env->assign().job().key());
          r->mutable_result()->set_ok(true);
          r->mutable_result()->set_applied_seed(env->assign().job().seed());
          sockets[i].send(zmq::buffer(EncodeEnvelope(reply)), zmq::send_flags::dontwait);
        }
      }
    }
    if (Clock::now() >= next_hb) {
      for (int i = 0; i < k; ++i) {
        if (!done[i]) sockets[i].send(zmq::buffer(hb_frame), zmq::send_flags::dontwait);
      }
      next_hb = Clock::now() + std::chrono::seconds(1);
    }
  }
}

// The flags of `vabs bench dispatch`.
struct DispatchFlags {
  int64_t jobs = 20000;
  int workers = 2, simulated = 0, prefetch = 32;
  int64_t parallel_jobs = -1;  // -1: --jobs, capped at kParallelDefaultCap
  bool keep = false, json = true;
};

void AddDispatchFlags(CLI::App& app, DispatchFlags& f) {
  app.option_defaults()->always_capture_default();
  app.add_option("--jobs", f.jobs, "noop jobs")->check(CLI::Range(int64_t{1}, int64_t{10000000}));
  app.add_option("--workers", f.workers, "`vabs worker` processes")->check(CLI::Range(0, 256));
  app.add_option("--simulated-workers", f.simulated,
                 "simulated workers instead (DEALER sockets on one thread of this process)")
      ->check(CLI::Range(0, 10000));
  app.add_option("--prefetch", f.prefetch, "jobs queued per worker beyond the running one")
      ->check(CLI::Range(0, 1024));
  app.add_option("--parallel-jobs", f.parallel_jobs,
                 "jobs for the GNU parallel baseline (default --jobs, at most " +
                     std::to_string(kParallelDefaultCap) + "; 0 skips it)")
      ->check(CLI::Range(int64_t{0}, int64_t{10000000}));
  app.add_flag("--json", f.json, "(always JSON)");
  app.add_flag("--keep", f.keep, "keep the temporary folder (database, logs)");
}

// The endpoint the coordinator wrote to `ep_file`; nullopt if it exited before writing one.
std::optional<std::string> WaitForEndpoint(pid_t coordinator, const std::string& ep_file) {
  while (true) {
    if (::waitpid(coordinator, nullptr, WNOHANG) == coordinator) return std::nullopt;
    auto text = ReadFile(ep_file);
    if (text.ok() && !text->empty()) return text->substr(0, text->find('\n'));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

// The coordinator's --json summary in `path`; an empty object if there is none.
nlohmann::json ReadCoordinatorJson(const std::string& path) {
  auto text = ReadFile(path);
  nlohmann::json c;
  try {
    c = nlohmann::json::parse(text.ok() ? *text : std::string("{}"));
  } catch (const std::exception&) {
  }
  return c;
}

// Jobs per second of `seq N | parallel -j2 true`; 0 (said on stderr) if GNU parallel fails.
double ParallelBaselineRate(int64_t parallel_jobs, const std::string& dir) {
  const auto t0 = Clock::now();
  const pid_t p =
      Spawn({"/bin/sh", "-c", "seq " + std::to_string(parallel_jobs) + " | parallel -j2 true"},
            dir + "/parallel.log", dir + "/parallel.log");
  const int prc = p > 0 ? Wait(p) : 127;
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  if (prc == 0) return parallel_jobs / s;
  std::fprintf(stderr, "vabs bench dispatch: GNU parallel failed (is it installed?)\n");
  return 0.0;
}

// The lean coordinator executable beside this binary, or "vabs" (this binary) without it.
std::string CoordinatorExecutable() {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "vabs";
  const auto lean = self.parent_path() / "vabs-coordinator";
  return std::filesystem::exists(lean, ec) ? lean.string() : "vabs";
}

// The coordinator's command line: `vabs coordinator ...`, or vabs-coordinator, which is that
// command already.
std::vector<std::string> CoordinatorArgs(const std::string& exe, const DispatchFlags& f,
                                         const std::string& dir, const std::string& ep_file) {
  std::vector<std::string> args = {exe};
  if (exe == "vabs") args.push_back("coordinator");
  const std::vector<std::string> flags = {
      "--noop-jobs", std::to_string(f.jobs), "--db", dir + "/bench.db", "--bind",
      "tcp://127.0.0.1:*", "--endpoint-file", ep_file, "--prefetch", std::to_string(f.prefetch),
      "--linger", "0.5", "--json"};
  args.insert(args.end(), flags.begin(), flags.end());
  return args;
}

// The bench's JSON line; `c` is the coordinator's summary.
nlohmann::json DispatchJson(const DispatchFlags& f, nlohmann::json c, const std::string& exe,
                            int64_t parallel_jobs, bool parallel_capped, double parallel_rate) {
  const double wall_rate = c["run_jobs_per_s"].get<double>();
  const double makespan_s = c.contains("schedule") && c["schedule"].is_object()
                                ? c["schedule"].value("makespan_s", 0.0)
                                : 0.0;
  const int64_t jobs_run = c.value("jobs_run", int64_t{0});
  const double rate = makespan_s > 0 ? jobs_run / makespan_s : wall_rate;
  nlohmann::json result = {{"bench", "dispatch"},
                           {"jobs", f.jobs},
                           {"workers", f.simulated > 0 ? 0 : f.workers},
                           {"simulated_workers", f.simulated},
                           {"prefetch", f.prefetch},
                           {"jobs_per_s", rate},
                           {"makespan_s", makespan_s},
                           {"wall_jobs_per_s", wall_rate},
                           {"coordinator", exe == "vabs" ? "vabs coordinator" : "vabs-coordinator"},
                           {"run_s", c["run_s"]},
                           {"setup_s", c["setup_s"]},
                           {"peak_rss_mb", c["peak_rss_mb"]},
                           {"parallel_jobs", parallel_jobs},
                           {"parallel_jobs_per_s", parallel_rate},
                           {"ratio_vs_parallel", parallel_rate > 0 ? rate / parallel_rate : 0.0},
                           {"durable", "sqlite wal, synchronous=normal"}};
  if (parallel_capped) {
    result["parallel_note"] = "GNU parallel ran " + std::to_string(parallel_jobs) + " of the " +
                              std::to_string(f.jobs) +
                              " jobs (its default cap; --parallel-jobs N to change it)";
  }
  return result;
}

}  // namespace

int RunBenchDispatch(int argc, char** argv) {
  CLI::App app{"Dispatch throughput: noop jobs through the coordinator vs GNU parallel."};
  DispatchFlags f;
  AddDispatchFlags(app, f);
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  // GNU parallel starts a process per job, some 60 a second on 2 cores: --jobs of them would
  // make the baseline take minutes. Its rate is per job, so a capped run measures the same.
  const bool parallel_capped = f.parallel_jobs < 0 && f.jobs > kParallelDefaultCap;
  const int64_t parallel_jobs =
      f.parallel_jobs < 0 ? std::min(f.jobs, kParallelDefaultCap) : f.parallel_jobs;
  if (f.simulated == 0 && f.workers == 0) {
    std::fprintf(stderr, "vabs bench dispatch: give --workers or --simulated-workers\n");
    return 2;
  }
  char tmpl[] = "/tmp/vabs-bench-dispatch-XXXXXX";
  if (mkdtemp(tmpl) == nullptr) {
    std::fprintf(stderr, "vabs bench dispatch: cannot create a temp folder under /tmp\n");
    return 1;
  }
  const std::string dir = tmpl;
  const std::string ep_file = dir + "/endpoint", out = dir + "/coordinator.json",
                    log = dir + "/coordinator.log";
  const std::string exe = CoordinatorExecutable();
  const pid_t coordinator = Spawn(CoordinatorArgs(exe, f, dir, ep_file), out, log);
  const std::optional<std::string> endpoint = WaitForEndpoint(coordinator, ep_file);
  if (!endpoint) {
    std::fprintf(stderr, "vabs bench dispatch: the coordinator exited early; see %s\n",
                 log.c_str());
    return 1;
  }
  std::vector<pid_t> pids;
  for (int i = 0; i < (f.simulated > 0 ? 0 : f.workers); ++i) {
    pids.push_back(Spawn({"vabs", "worker", "--connect", *endpoint, "--give-up-after", "10"},
                         dir + "/workers.log", dir + "/workers.log"));
  }
  if (f.simulated > 0) RunSimulatedWorkers(*endpoint, f.simulated);
  const int rc = Wait(coordinator);
  WaitBounded(pids, std::chrono::milliseconds(5000));
  nlohmann::json c = ReadCoordinatorJson(out);
  if (rc != 0 || !c.contains("run_jobs_per_s")) {
    std::fprintf(stderr, "vabs bench dispatch: coordinator failed (exit %d); see %s\n", rc,
                 log.c_str());
    return 1;
  }
  const double parallel_rate = parallel_jobs > 0 ? ParallelBaselineRate(parallel_jobs, dir) : 0.0;
  const nlohmann::json result = DispatchJson(f, c, exe, parallel_jobs, parallel_capped, parallel_rate);
  std::printf("%s\n", result.dump().c_str());
  if (!f.keep) {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  return 0;
}

}  // namespace vabs::bench
