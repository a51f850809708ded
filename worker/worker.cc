// The worker loop: this thread owns the socket, the compute thread owns the job. They talk
// over an inproc PAIR socket, so a job that finishes wakes the poll at once.
#include "worker/worker.h"

#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>
#include <thread>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "coordinator/curve_auth.h"
#include "jobs/job.h"
#include "shared/artifact_store.h"
#include "shared/log.h"
#include "shared/version.h"
#include "shared/wire.h"

namespace vabs::worker {
namespace {

using Clock = std::chrono::steady_clock;
using Millis = std::chrono::milliseconds;

// This worker's CURVE identity and the coordinator key it trusts; empty keys: plain TCP.
struct CurveClient {
  KeyPair keys;
  std::string server_public;
  bool enabled() const { return !server_public.empty(); }
};

// The socket setup of the worker side, in one place. A frame over kMaxFrameBytes from the
// coordinator makes libzmq drop the connection (the worker then reconnects).
std::unique_ptr<zmq::socket_t> MakeDealer(zmq::context_t& context, const std::string& endpoint,
                                          const CurveClient& curve) {
  auto dealer = std::make_unique<zmq::socket_t>(context, zmq::socket_type::dealer);
  dealer->set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
  dealer->set(zmq::sockopt::linger, 0);
  if (curve.enabled()) {
    // The keys were checked when the worker started; this cannot fail on them now.
    Status s = coordinator::ConfigureCurveClient(*dealer, curve.keys, curve.server_public);
    VABS_CHECK(s.ok());
  }
  dealer->connect(endpoint);
  return dealer;
}

// Runs one job at a time on its own thread and signals completion on an inproc socket.
class ComputeThread {
 public:
  struct Outcome {
    std::string lease;
    std::optional<proto::JobResult> result;  // empty: cancelled, hand the job back
  };

  ComputeThread(zmq::context_t& context, std::string address, int threads)
      : context_(context),
        address_(std::move(address)),
        threads_(threads),
        thread_([this] { Loop(); }) {}

  ~ComputeThread() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
      cancelled_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }

  // Queues a job; they run in order.
  void Start(proto::Assign assign, const std::string& store_override) {
    std::lock_guard<std::mutex> lock(mu_);
    if (!store_override.empty()) assign.set_store_root(store_override);
    queue_.push_back(std::move(assign));
    cv_.notify_all();
  }
  // Cancels the running job and returns the lease tokens of the queued ones (not started).
  std::vector<std::string> Cancel() {
    std::lock_guard<std::mutex> lock(mu_);
    cancelled_ = true;
    std::vector<std::string> queued;
    for (const auto& a : queue_) queued.push_back(a.lease_token());
    queue_.clear();
    return queued;
  }

  // The finished jobs, once the PAIR socket said so.
  std::vector<Outcome> Take() {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<Outcome> o = std::move(outcomes_);
    outcomes_.clear();
    return o;
  }

  // Latest progress of the running job, once.
  std::optional<jobs::ProgressUpdate> TakeProgress() {
    std::lock_guard<std::mutex> lock(mu_);
    auto p = progress_;
    progress_.reset();
    return p;
  }

 private:
  void Loop() {
    zmq::socket_t signal(context_, zmq::socket_type::pair);
    signal.connect(address_);
    while (true) {
      proto::Assign assign;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return quit_ || !queue_.empty(); });
        if (quit_) return;
        assign = std::move(queue_.front());
        queue_.pop_front();
      }
      Outcome outcome{assign.lease_token(), Run(assign)};
      {
        std::lock_guard<std::mutex> lock(mu_);
        outcomes_.push_back(std::move(outcome));
      }
      signal.send(zmq::str_buffer("done"), zmq::send_flags::none);
    }
  }

  std::optional<proto::JobResult> Run(const proto::Assign& assign) {
    const proto::JobSpec& spec = assign.job();
    jobs::JobContext context;
    context.store_root = assign.store_root();
    context.threads = threads_;
    context.cancelled = &cancelled_;
    context.progress = [this](const jobs::ProgressUpdate& p) {
      std::lock_guard<std::mutex> lock(mu_);
      progress_ = p;
    };
    std::optional<ArtifactStore> store;
    std::string staging;
    if (!context.store_root.empty()) {
      store.emplace(context.store_root);
      auto dir = store->CreateStaging(spec.key());
      if (!dir.ok()) return Failed(spec, dir.status().ToString());
      staging = *dir;
      context.output_dir = staging;
    }
    Result<proto::JobResult> result = Status::Internal("not run");
    try {
      result = jobs::RunJob(spec, context);
    } catch (const std::exception& e) {
      result = Status::Internal(std::string("job threw: ") + e.what());
    }
    if (!result.ok() && result.status().code() == StatusCode::kCancelled) {
      if (store) store->Discard(staging);
      return std::nullopt;
    }
    if (!result.ok()) {
      if (store) store->Discard(staging);
      return Failed(spec, result.status().ToString());
    }
    proto::JobResult r = std::move(result).value();
    if (store && r.ok()) {
      Status s = store->Commit(staging, spec.key(), &r);
      if (!s.ok()) return Failed(spec, "storing the result: " + s.ToString());
    } else if (store) {
      store->Discard(staging);
    }
    return r;
  }

  static proto::JobResult Failed(const proto::JobSpec& spec, const std::string& error) {
    proto::JobResult r;
    r.set_key(spec.key());
    r.set_ok(false);
    r.set_failure(proto::TRANSIENT);
    r.set_applied_seed(spec.seed());
    r.set_code_version(CodeVersion());
    r.set_error(error);
    return r;
  }

  zmq::context_t& context_;
  std::string address_;
  int threads_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool quit_ = false;
  std::atomic<bool> cancelled_{false};
  std::deque<proto::Assign> queue_;
  std::vector<Outcome> outcomes_;
  std::optional<jobs::ProgressUpdate> progress_;
  std::thread thread_;  // last: starts after the members it uses
};

std::string Hostname() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof(buf) - 1) != 0) return "localhost";
  return buf;
}

class Session {
 public:
  Session(const WorkerOptions& options, CurveClient curve)
      : options_(options),
        curve_(std::move(curve)),
        id_(options.worker_id.empty() ? Hostname() + "-" + std::to_string(::getpid())
                                      : options.worker_id),
        signal_(context_, zmq::socket_type::pair),
        signal_address_("inproc://compute-" + std::to_string(reinterpret_cast<uintptr_t>(this))) {
    signal_.bind(signal_address_);
    compute_ = std::make_unique<ComputeThread>(context_, signal_address_, options.threads);
  }

  Status Run() {
    Connect();
    auto backoff = options_.reconnect_min;
    while (true) {
      if (Terminating()) return HandBack("SIGTERM");
      const auto now = Clock::now();
      zmq::pollitem_t items[] = {{dealer_->handle(), 0, ZMQ_POLLIN, 0},
                                 {signal_.handle(), 0, ZMQ_POLLIN, 0}};
      const auto timeout = std::clamp(std::chrono::duration_cast<Millis>(next_heartbeat_ - now),
                                      Millis(0), Millis(100));
      try {
        zmq::poll(items, 2, timeout);
      } catch (const zmq::error_t& e) {
        if (e.num() != EINTR) return Status::Internal(std::string("poll: ") + e.what());
        continue;
      }
      if (items[1].revents & ZMQ_POLLIN) FinishJob();
      if (items[0].revents & ZMQ_POLLIN) {
        std::optional<Status> end = ReadMessages();
        if (end) return *end;
        backoff = options_.reconnect_min;
      }
      const auto after = Clock::now();
      if (after >= next_heartbeat_) SendHeartbeat(after);
      if (after - last_heard_ > options_.heartbeat_interval * options_.liveness) {
        VABS_LOG(Warning) << "no word from " << options_.connect << " for " << options_.liveness
                          << " heartbeats; reconnecting in " << backoff.count() << " ms"
                          << (curve_.enabled()
                                  ? " (with CURVE: is this worker's public key on the "
                                    "coordinator's allow-list, and --server-key its key?)"
                                  : " (a coordinator with CURVE ignores a worker without "
                                    "--curve-secret)");
        dealer_.reset();
        if (!SleepUnlessTerminated(backoff)) return HandBack("SIGTERM");
        backoff = std::min(backoff * 2, options_.reconnect_max);
        Connect();
      }
    }
  }

 private:
  bool Terminating() const { return options_.terminate != nullptr && options_.terminate->load(); }

  void Connect() {
    dealer_ = MakeDealer(context_, options_.connect, curve_);
    last_heard_ = Clock::now();
    if (leases_.empty()) {
      SendReady();
      return;
    }
    // Still holding jobs: name each, so the coordinator re-binds them to this connection.
    for (const auto& token : leases_) {
      proto::Envelope env;
      env.mutable_heartbeat()->set_lease_token(token);
      Send(env);
    }
    next_heartbeat_ = Clock::now() + options_.heartbeat_interval;
  }

  void Send(const proto::Envelope& env) {
    const std::string frame = EncodeEnvelope(env);
    try {
      dealer_->send(zmq::buffer(frame), zmq::send_flags::dontwait);
    } catch (const zmq::error_t& e) {
      VABS_LOG(Warning) << "send " << BodyName(env) << ": " << e.what();
    }
  }

  void SendReady() {
    proto::Envelope env;
    auto* r = env.mutable_ready();
    r->set_worker_id(id_);
    for (const auto& c : jobs::Capabilities()) r->add_capabilities(c);
    r->set_threads(options_.threads);
    r->set_hostname(Hostname());
    r->set_code_version(CodeVersion());
    Send(env);
  }

  void SendHeartbeat(Clock::time_point now) {
    proto::Envelope env;
    auto progress = compute_->TakeProgress();
    const std::string running = leases_.empty() ? std::string() : leases_.front();
    if (!running.empty() && progress) {
      auto* p = env.mutable_progress();
      p->set_lease_token(running);
      p->set_step(progress->step);
      p->set_total_steps(progress->total_steps);
      p->set_loss(progress->loss);
      p->set_eta_s(progress->eta_s);
    } else {
      env.mutable_heartbeat()->set_lease_token(running);
    }
    Send(env);
    next_heartbeat_ = now + options_.heartbeat_interval;
  }

  // Handles what arrived; a value ends the session.
  std::optional<Status> ReadMessages() {
    while (true) {
      zmq::message_t msg;
      zmq::recv_result_t got;
      try {
        got = dealer_->recv(msg, zmq::recv_flags::dontwait);
      } catch (const zmq::error_t& e) {
        VABS_LOG(Warning) << "receive: " << e.what();
        return std::nullopt;
      }
      if (!got) return std::nullopt;
      last_heard_ = Clock::now();
      auto env = DecodeEnvelope(msg.to_string_view());
      if (!env.ok()) {
        VABS_LOG(Warning) << "dropped a frame from the coordinator: " << env.status().ToString();
        continue;
      }
      switch (env->body_case()) {
        case proto::Envelope::kAssign:
          // Runs after the jobs already here (the coordinator may queue one ahead).
          if (leases_.empty()) next_heartbeat_ = Clock::now() + options_.heartbeat_interval;
          leases_.push_back(env->assign().lease_token());
          compute_->Start(env->assign(), options_.store_root);
          break;
        case proto::Envelope::kIdle:
          if (leases_.empty()) SendReady();
          break;
        case proto::Envelope::kReject:
          return Status::FailedPrecondition("the coordinator rejected this worker: " +
                                            env->reject().reason());
        case proto::Envelope::kShutdown:
          VABS_LOG(Info) << "the coordinator says the study is over; " << jobs_done_
                         << " jobs run here";
          if (!leases_.empty()) return HandBack("coordinator shutdown");
          return Status::Ok();
        default:
          break;  // HEARTBEAT: being heard is all it says
      }
    }
  }

  void FinishJob() {
    zmq::message_t msg;
    while (signal_.recv(msg, zmq::recv_flags::dontwait)) {
      for (auto& outcome : compute_->Take()) {
        proto::Envelope env;
        if (outcome.result) {
          auto* r = env.mutable_result();
          r->set_lease_token(outcome.lease);
          *r->mutable_result() = std::move(*outcome.result);
          ++jobs_done_;
        } else {
          env.mutable_release()->set_lease_token(outcome.lease);
          env.mutable_release()->set_reason("cancelled");
        }
        leases_.erase(std::remove(leases_.begin(), leases_.end(), outcome.lease), leases_.end());
        Send(env);
      }
    }
  }

  // SIGTERM or shutdown while busy: cancel the job and give it back; not a failure.
  Status HandBack(const std::string& reason) {
    if (!leases_.empty()) {
      compute_->Cancel();  // the queued jobs are released below, after the running one
      // Wait a little for the running job to notice; a result that races in is delivered.
      zmq::pollitem_t items[] = {{signal_.handle(), 0, ZMQ_POLLIN, 0}};
      try {
        zmq::poll(items, 1, Millis(2000));
      } catch (const zmq::error_t&) {
      }
      if (items[0].revents & ZMQ_POLLIN) FinishJob();
      for (const auto& token : leases_) {
        proto::Envelope env;
        env.mutable_release()->set_lease_token(token);
        env.mutable_release()->set_reason(reason);
        Send(env);
        VABS_LOG(Info) << "handed job lease " << token << " back (" << reason << ")";
      }
      leases_.clear();
    } else if (dealer_) {
      proto::Envelope env;
      env.mutable_release()->set_reason(reason);  // no lease: just "I am leaving"
      Send(env);
    }
    if (dealer_) dealer_->set(zmq::sockopt::linger, 1000);
    dealer_.reset();  // flushes the last message within the linger
    return Status::Ok();
  }

  bool SleepUnlessTerminated(Millis total) {
    const auto until = Clock::now() + total;
    while (Clock::now() < until) {
      if (Terminating()) return false;
      std::this_thread::sleep_for(Millis(20));
    }
    return true;
  }

  const WorkerOptions& options_;
  const CurveClient curve_;
  const std::string id_;
  zmq::context_t context_{1};
  zmq::socket_t signal_;
  std::string signal_address_;
  std::unique_ptr<ComputeThread> compute_;
  std::unique_ptr<zmq::socket_t> dealer_;
  std::deque<std::string> leases_;  // the running job's first, then the queued ones
  Clock::time_point last_heard_ = Clock::now();
  Clock::time_point next_heartbeat_ = Clock::now();
  int64_t jobs_done_ = 0;
};

}  // namespace

Status RunWorker(const WorkerOptions& options) {
  if (options.curve_secret_path.empty() != options.server_key_path.empty()) {
    return Status::InvalidArgument(
        "CURVE needs both this worker's secret key and the coordinator's public key "
        "(--curve-secret FILE --server-key FILE), or neither");
  }
  CurveClient curve;
  if (!options.curve_secret_path.empty()) {
    VABS_ASSIGN_OR_RETURN(curve.keys,
                          coordinator::LoadKeyPairFromSecret(options.curve_secret_path));
    VABS_ASSIGN_OR_RETURN(curve.server_public, LoadPublicKey(options.server_key_path));
    VABS_LOG(Info) << "CURVE on: worker key " << curve.keys.public_key << ", trusting server key "
                   << curve.server_public;
  }
  try {
    Session session(options, std::move(curve));
    return session.Run();
  } catch (const zmq::error_t& e) {
    return Status::Unavailable("worker socket to " + options.connect + ": " + e.what() +
                               "; check --connect (e.g. tcp://127.0.0.1:5555)");
  }
}

}  // namespace vabs::worker
