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

#include <fcntl.h>
#include <spawn.h>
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
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "shared/textproto.h"
#include "shared/version.h"
#include "shared/wire.h"

extern char** environ;

namespace vabs::bench {
namespace {

using Clock = std::chrono::steady_clock;

// The GNU parallel baseline's job count unless --parallel-jobs says otherwise.
constexpr int64_t kParallelDefaultCap = 1000;

pid_t Spawn(const std::vector<std::string>& args, const std::string& out, const std::string& err) {
  std::vector<std::string> copy = args;
  std::vector<char*> argv;
  for (auto& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 1, out.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_addopen(&actions, 2, err.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  pid_t pid = -1;
  const char* exe = args[0] == "vabs" ? "/proc/self/exe" : args[0].c_str();
  const int rc = posix_spawn(&pid, exe, &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  return rc == 0 ? pid : -1;
}

int Wait(pid_t pid) {
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// Waits for a worker process only so long: `grace`, then SIGTERM, 5 s, then SIGKILL, saying
// so on stderr. A worker that never reached the coordinator must not hang the benchmark.
int WaitBounded(pid_t pid, std::chrono::milliseconds grace) {
  for (int sig : {SIGTERM, SIGKILL}) {
    const auto deadline = Clock::now() + grace;
    while (Clock::now() < deadline) {
      int status = 0;
      if (::waitpid(pid, &status, WNOHANG) == pid) {
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    std::fprintf(stderr, "vabs bench dispatch: worker pid %d still running %lld ms after the "
                 "coordinator ended; sending %s\n", static_cast<int>(pid),
                 static_cast<long long>(grace.count()), sig == SIGTERM ? "SIGTERM" : "SIGKILL");
    ::kill(pid, sig);
    grace = std::chrono::milliseconds(5000);
  }
  return Wait(pid);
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

// The lean coordinator executable beside this binary, or "vabs" (this binary) without it.
std::string CoordinatorExecutable() {
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "vabs";
  const auto lean = self.parent_path() / "vabs-coordinator";
  return std::filesystem::exists(lean, ec) ? lean.string() : "vabs";
}

}  // namespace

int RunBenchDispatch(int argc, char** argv) {
  CLI::App app{"Dispatch throughput: noop jobs through the coordinator vs GNU parallel."};
  app.option_defaults()->always_capture_default();
  int64_t jobs = 20000;
  int workers = 2, simulated = 0, prefetch = 32;
  int64_t parallel_jobs = -1;
  bool keep = false;
  app.add_option("--jobs", jobs, "noop jobs")->check(CLI::Range(int64_t{1}, int64_t{10000000}));
  app.add_option("--workers", workers, "`vabs worker` processes")->check(CLI::Range(0, 256));
  app.add_option("--simulated-workers", simulated,
                 "simulated workers instead (DEALER sockets on one thread of this process)")
      ->check(CLI::Range(0, 10000));
  app.add_option("--prefetch", prefetch, "jobs queued per worker beyond the running one")
      ->check(CLI::Range(0, 1024));
  app.add_option("--parallel-jobs", parallel_jobs,
                 "jobs for the GNU parallel baseline (default --jobs, at most " +
                     std::to_string(kParallelDefaultCap) + "; 0 skips it)")
      ->check(CLI::Range(int64_t{0}, int64_t{10000000}));
  bool json = true;
  app.add_flag("--json", json, "(always JSON)");
  app.add_flag("--keep", keep, "keep the temporary folder (database, logs)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  // GNU parallel starts a process per job, some 60 a second on 2 cores: --jobs of them would
  // make the baseline take minutes. Its rate is per job, so a capped run measures the same.
  const bool parallel_capped = parallel_jobs < 0 && jobs > kParallelDefaultCap;
  if (parallel_jobs < 0) parallel_jobs = std::min(jobs, kParallelDefaultCap);
  if (simulated == 0 && workers == 0) {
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
  const std::string coordinator_exe = CoordinatorExecutable();
  std::vector<std::string> coordinator_args = {coordinator_exe};
  // `vabs coordinator ...`; vabs-coordinator is that command already.
  if (coordinator_exe == "vabs") coordinator_args.push_back("coordinator");
  for (const std::string& a :
       {std::string("--noop-jobs"), std::to_string(jobs), std::string("--db"), dir + "/bench.db",
        std::string("--bind"), std::string("tcp://127.0.0.1:*"), std::string("--endpoint-file"),
        ep_file, std::string("--prefetch"), std::to_string(prefetch), std::string("--linger"),
        std::string("0.5"), std::string("--json")}) {
    coordinator_args.push_back(a);
  }
  const pid_t coordinator = Spawn(coordinator_args, out, log);
  std::string endpoint;
  while (endpoint.empty()) {
    if (::waitpid(coordinator, nullptr, WNOHANG) == coordinator) {
      std::fprintf(stderr, "vabs bench dispatch: the coordinator exited early; see %s\n",
                   log.c_str());
      return 1;
    }
    auto text = ReadFile(ep_file);
    if (text.ok() && !text->empty())
      endpoint = text->substr(0, text->find('\n'));
    else
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::vector<pid_t> pids;
  for (int i = 0; i < (simulated > 0 ? 0 : workers); ++i) {
    pids.push_back(Spawn({"vabs", "worker", "--connect", endpoint, "--give-up-after", "10"},
                         dir + "/workers.log", dir + "/workers.log"));
  }
  if (simulated > 0) RunSimulatedWorkers(endpoint, simulated);
  const int rc = Wait(coordinator);
  for (pid_t p : pids) WaitBounded(p, std::chrono::milliseconds(5000));
  auto text = ReadFile(out);
  nlohmann::json c;
  try {
    c = nlohmann::json::parse(text.ok() ? *text : std::string("{}"));
  } catch (const std::exception&) {
  }
  if (rc != 0 || !c.contains("run_jobs_per_s")) {
    std::fprintf(stderr, "vabs bench dispatch: coordinator failed (exit %d); see %s\n", rc,
                 log.c_str());
    return 1;
  }

  double parallel_rate = 0.0;
  if (parallel_jobs > 0) {
    const auto t0 = Clock::now();
    const pid_t p =
        Spawn({"/bin/sh", "-c", "seq " + std::to_string(parallel_jobs) + " | parallel -j2 true"},
              dir + "/parallel.log", dir + "/parallel.log");
    const int prc = p > 0 ? Wait(p) : 127;
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    if (prc == 0)
      parallel_rate = parallel_jobs / s;
    else
      std::fprintf(stderr, "vabs bench dispatch: GNU parallel failed (is it installed?)\n");
  }
  const double wall_rate = c["run_jobs_per_s"].get<double>();
  const double makespan_s = c.contains("schedule") && c["schedule"].is_object()
                                ? c["schedule"].value("makespan_s", 0.0)
                                : 0.0;
  const int64_t jobs_run = c.value("jobs_run", int64_t{0});
  const double rate = makespan_s > 0 ? jobs_run / makespan_s : wall_rate;
  nlohmann::json result = {{"bench", "dispatch"},
                           {"jobs", jobs},
                           {"workers", simulated > 0 ? 0 : workers},
                           {"simulated_workers", simulated},
                           {"prefetch", prefetch},
                           {"jobs_per_s", rate},
                           {"makespan_s", makespan_s},
                           {"wall_jobs_per_s", wall_rate},
                           {"run_s", c["run_s"]},
                           {"coordinator",
                            coordinator_exe == "vabs" ? "vabs coordinator" : "vabs-coordinator"},
                           {"setup_s", c["setup_s"]},
                           {"peak_rss_mb", c["peak_rss_mb"]},
                           {"parallel_jobs", parallel_jobs},
                           {"parallel_jobs_per_s", parallel_rate},
                           {"ratio_vs_parallel", parallel_rate > 0 ? rate / parallel_rate : 0.0},
                           {"durable", "sqlite wal, synchronous=normal"}};
  if (parallel_capped) {
    result["parallel_note"] = "GNU parallel ran " + std::to_string(parallel_jobs) + " of the " +
                              std::to_string(jobs) +
                              " jobs (its default cap; --parallel-jobs N to change it)";
  }
  std::printf("%s\n", result.dump().c_str());
  if (!keep) {
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  return 0;
}

}  // namespace vabs::bench
