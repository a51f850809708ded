// The worker loop: this thread owns the socket, the compute thread owns the job. They talk
// over an inproc PAIR socket, so a job that finishes wakes the poll at once.
#include "worker/worker.h"

#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "shared/curve_client.h"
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
    Status s = ConfigureCurveClient(*dealer, curve.keys, curve.server_public);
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

  ComputeThread(zmq::context_t& context, std::string address, std::string device)
      : context_(context),
        address_(std::move(address)),
        device_(std::move(device)),
        thread_([this] { Loop(); }) {}

  ~ComputeThread() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
      terminating_ = true;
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
  // Cancels the running job and every later one (the worker is leaving) and returns the lease
  // tokens of the queued ones (not started).
  std::vector<std::string> Cancel() {
    std::lock_guard<std::mutex> lock(mu_);
    terminating_ = true;
    cancelled_ = true;
    std::vector<std::string> queued;
    for (const auto& a : queue_) queued.push_back(a.lease_token());
    queue_.clear();
    return queued;
  }

  // Drops the job of `lease`: a queued one is removed (true); a running one is cancelled
  // unless only_queued (its outcome then comes back as cancelled); false if it is not here or
  // only_queued and it runs.
  bool Drop(const std::string& lease, bool only_queued) {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = queue_.begin(); it != queue_.end(); ++it) {
      if (it->lease_token() == lease) {
        queue_.erase(it);
        return true;
      }
    }
    if (!only_queued && running_ == lease) cancelled_ = true;
    return false;
  }

  // The finished jobs, once the PAIR socket said so.
  std::vector<Outcome> Take() {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<Outcome> o = std::move(outcomes_);
    outcomes_.clear();
    return o;
  }

  // Latest progress of the running job (with its lease), once; with `lease`, only if it is
  // that lease's.
  struct LeaseProgress {
    std::string lease;
    jobs::ProgressUpdate update;
  };
  std::optional<LeaseProgress> TakeProgress(const std::string& lease = "") {
    std::lock_guard<std::mutex> lock(mu_);
    if (!lease.empty() && progress_ && progress_->lease != lease) return std::nullopt;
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
        running_ = assign.lease_token();
        cancelled_ = terminating_;  // a Drop of the previous job does not carry over
      }
      Outcome outcome{assign.lease_token(), Run(assign)};
      {
        std::lock_guard<std::mutex> lock(mu_);
        running_.clear();
        outcomes_.push_back(std::move(outcome));
      }
      signal.send(zmq::str_buffer("done"), zmq::send_flags::none);
    }
  }

  std::optional<proto::JobResult> Run(const proto::Assign& assign) {
    const proto::JobSpec& spec = assign.job();
    jobs::JobContext context;
    context.store_root = assign.store_root();
    // The study fixes a job's threads (they change a learning job's weights), never this
    // worker's --threads: two workers give one answer.
    context.threads = spec.compute_threads() > 0 ? spec.compute_threads() : 1;
    context.device = device_;
    context.cancelled = &cancelled_;
    // Tagged with its lease: an update the coordinator has not seen when the job ends must
    // never go out under the next job's lease.
    context.progress = [this, lease = assign.lease_token()](const jobs::ProgressUpdate& p) {
      std::lock_guard<std::mutex> lock(mu_);
      progress_ = LeaseProgress{lease, p};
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
      if (!s.ok()) {
        store->Discard(staging);  // a full disk must not keep the job's outputs as well
        return Failed(spec, "storing the result: " + s.ToString());
      }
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
  std::string device_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool quit_ = false;
  bool terminating_ = false;          // Cancel() was called: every job is cancelled
  std::string running_;               // lease of the running job
  std::atomic<bool> cancelled_{false};
  std::deque<proto::Assign> queue_;
  std::vector<Outcome> outcomes_;
  std::optional<LeaseProgress> progress_;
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
    compute_ = std::make_unique<ComputeThread>(context_, signal_address_, options.device);
  }

  Status Run() {
    Connect();
    auto backoff = options_.reconnect_min;
    while (true) {
      if (Terminating()) return HandBack("SIGTERM");
      if (GaveUp()) return GiveUp();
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
      if (after >= next_heartbeat_) {
        SendHeartbeat(after);
        ResendUnacked(after, /*all=*/false);
      }
      if (after - last_heard_ > options_.heartbeat_interval * options_.liveness) {
        VABS_LOG(Warning) << "no word from " << options_.connect << " for " << options_.liveness
                          << " heartbeats; reconnecting in " << backoff.count() << " ms"
                          << (heard_ever_ ? ""
                              : curve_.enabled()
                                  ? " (with CURVE: is this worker's public key on the "
                                    "coordinator's allow-list, and --server-key its key?)"
                                  : " (a coordinator with CURVE ignores a worker without "
                                    "--curve-secret)");
        dealer_.reset();
        if (!SleepUnlessTerminated(backoff)) {
          if (Terminating()) return HandBack("SIGTERM");
          return GiveUp();
        }
        backoff = std::min(backoff * 2, options_.reconnect_max);
        Connect();
      }
    }
  }

 private:
  // A finished job's RESULT, kept until the coordinator acknowledges it.
  struct Unacked {
    std::string frame;
    Clock::time_point sent;
  };

  bool Terminating() const { return options_.terminate != nullptr && options_.terminate->load(); }

  bool GaveUp() const {
    return options_.give_up_after.count() > 0 &&
           Clock::now() - last_contact_ > options_.give_up_after;
  }

  Status GiveUp() {
    const auto silent_s =
        std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - last_contact_).count();
    Status s = Status::Unavailable(
        "no coordinator answered at " + options_.connect + " for " + std::to_string(silent_s) +
        " s (--give-up-after " +
        std::to_string(std::chrono::duration_cast<std::chrono::seconds>(options_.give_up_after)
                           .count()) +
        "); check that the coordinator runs and --connect names its address");
    if (!leases_.empty() || !unacked_.empty()) (void)HandBack("giving up");
    return s;
  }

  void Connect() {
    dealer_ = MakeDealer(context_, options_.connect, curve_);
    heard_on_this_connection_ = false;
    last_heard_ = Clock::now();
    // Results first: the coordinator must see them before a READY (which frees what this
    // worker no longer names) or a heartbeat.
    ResendUnacked(Clock::now(), /*all=*/true);
    if (leases_.empty()) {
      SendReady();
    } else {
      // Still holding jobs: name each, so the coordinator re-binds them to this connection.
      SendHeartbeat(Clock::now());
    }
    next_heartbeat_ = Clock::now() + options_.heartbeat_interval;
  }

  void Send(const proto::Envelope& env) {
    if (!dealer_) return;  // between connections: what matters is re-sent on the next
    const std::string frame = EncodeEnvelope(env);
    SendFrame(frame, BodyName(env));
  }

  void SendFrame(const std::string& frame, const char* what) {
    if (!dealer_) return;
    try {
      dealer_->send(zmq::buffer(frame), zmq::send_flags::dontwait);
    } catch (const zmq::error_t& e) {
      VABS_LOG(Warning) << "send " << what << ": " << e.what();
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
    ready_sent_ = Clock::now();
  }

  // A heartbeat names every lease held and every result not yet acknowledged; the running
  // job's progress goes with it.
  void SendHeartbeat(Clock::time_point now) {
    proto::Envelope env;
    auto* hb = env.mutable_heartbeat();
    hb->set_worker_id(id_);
    if (!leases_.empty()) hb->set_lease_token(leases_.front());
    for (const auto& token : leases_) hb->add_lease_tokens(token);
    for (const auto& [token, u] : unacked_) hb->add_lease_tokens(token);
    Send(env);
    SendProgress();
    next_heartbeat_ = now + options_.heartbeat_interval;
  }

  // The running job's latest progress, if it has news and its lease is still held.
  void SendProgress() {
    auto progress = compute_->TakeProgress();
    if (!progress || std::find(leases_.begin(), leases_.end(), progress->lease) == leases_.end()) {
      return;
    }
    proto::Envelope env;
    FillProgress(*progress, env.mutable_progress());
    Send(env);
  }

  static void FillProgress(const ComputeThread::LeaseProgress& from, proto::Progress* p) {
    const jobs::ProgressUpdate& u = from.update;
    p->set_lease_token(from.lease);
    p->set_step(u.step);
    p->set_total_steps(u.total_steps);
    p->set_loss(u.loss);
    p->set_eta_s(u.eta_s);
    p->set_samples_per_s(u.samples_per_s);
  }

  // Re-sends the results not acknowledged: all of them (after a reconnect), or those
  // unanswered for a liveness window (a coordinator that restarted lost them).
  void ResendUnacked(Clock::time_point now, bool all) {
    if (!dealer_) return;
    const auto patience = options_.heartbeat_interval * options_.liveness;
    int resent = 0;
    for (auto& [token, u] : unacked_) {
      if (!all && now - u.sent < patience) continue;
      SendFrame(u.frame, "result");
      u.sent = now;
      ++resent;
    }
    if (resent > 0) {
      VABS_LOG(Info) << "re-sent " << resent << " result" << (resent > 1 ? "s" : "")
                     << " not yet acknowledged";
    }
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
      if (!heard_on_this_connection_) {
        heard_on_this_connection_ = true;
        heard_ever_ = true;
        VABS_LOG(Info) << "connected to " << options_.connect;
      }
      last_heard_ = last_contact_ = Clock::now();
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
        case proto::Envelope::kAck:
          unacked_.erase(env->ack().lease_token());
          break;
        case proto::Envelope::kRevoke:
          OnRevoke(env->revoke());
          break;
        case proto::Envelope::kIdle:
          // "Send READY" (the coordinator does not know this connection). One already on its
          // way answers it: a second would arrive after an ASSIGN and read as a restart.
          if (leases_.empty() &&
              Clock::now() - ready_sent_ > options_.heartbeat_interval * options_.liveness) {
            SendReady();
          }
          break;
        case proto::Envelope::kReject:
          return Status::FailedPrecondition("the coordinator rejected this worker: " +
                                            env->reject().reason());
        case proto::Envelope::kShutdown:
          VABS_LOG(Info) << "the coordinator says the study is over"
                         << (env->shutdown().reason().empty() ? ""
                                                              : " (" + env->shutdown().reason() + ")")
                         << "; " << jobs_done_ << " jobs run here";
          unacked_.clear();  // nothing is left to record
          if (!leases_.empty()) return HandBack("coordinator shutdown");
          return Status::Ok();
        default:
          break;  // HEARTBEAT: being heard is all it says
      }
    }
  }

  void OnRevoke(const proto::Revoke& revoke) {
    for (const auto& token : revoke.lease_tokens()) {
      unacked_.erase(token);  // a result the coordinator cannot use any more
      auto held = std::find(leases_.begin(), leases_.end(), token);
      if (held == leases_.end()) continue;
      const bool dropped = compute_->Drop(token, revoke.only_queued());
      if (revoke.only_queued() && !dropped) continue;  // it runs already: keep it
      VABS_LOG(Info) << "job lease " << token << " revoked: " << revoke.reason();
      leases_.erase(held);
      if (revoke.only_queued()) {
        proto::Envelope env;
        env.mutable_release()->set_lease_token(token);
        env.mutable_release()->set_reason("handed back unstarted for an idle worker");
        Send(env);
      } else if (!dropped) {
        revoked_.insert(token);  // running: its cancelled outcome is not reported
      }
    }
  }

  void FinishJob() {
    zmq::message_t msg;
    while (signal_.recv(msg, zmq::recv_flags::dontwait)) {
      for (auto& outcome : compute_->Take()) {
        if (revoked_.erase(outcome.lease) > 0) continue;  // the coordinator dropped it
        if (!outcome.result && Terminating()) continue;   // HandBack releases it
        leases_.erase(std::remove(leases_.begin(), leases_.end(), outcome.lease), leases_.end());
        proto::Envelope env;
        if (outcome.result) {
          auto* r = env.mutable_result();
          r->set_lease_token(outcome.lease);
          r->set_worker_id(id_);
          *r->mutable_result() = std::move(*outcome.result);
          // The update no heartbeat carried: the coordinator records where the job ended, not
          // where the last heartbeat found it.
          if (auto last = compute_->TakeProgress(outcome.lease)) {
            FillProgress(*last, r->mutable_progress());
          }
          ++jobs_done_;
          Unacked& u = unacked_[outcome.lease];
          u.frame = EncodeEnvelope(env);
          u.sent = Clock::now();
          SendFrame(u.frame, "result");
        } else {
          env.mutable_release()->set_lease_token(outcome.lease);
          env.mutable_release()->set_reason("cancelled");
          Send(env);
        }
      }
    }
  }

  // SIGTERM, giving up, or shutdown while busy: cancel the jobs and give them back (not a
  // failure); results not yet acknowledged are sent once more. Works between connections
  // too: a fresh socket carries the last messages within its linger.
  Status HandBack(const std::string& reason) {
    if (!leases_.empty()) {
      compute_->Cancel();  // the queued jobs are released below, after the running one
      // Wait a little for the running job to notice; a result that races in is delivered.
      // Heartbeats go on meanwhile: a job that notices late must not make the coordinator
      // count this worker lost (a failure) before the RELEASE arrives.
      // A heartbeat only when one is due: the poll's timeout rounds down to 0 ms in the last
      // millisecond, and a heartbeat per wake-up there was a flood the coordinator's rate
      // limit refused, the RELEASE after it too.
      const auto until = Clock::now() + Millis(2000);
      for (auto now = Clock::now(); now < until; now = Clock::now()) {
        zmq::pollitem_t items[] = {{signal_.handle(), 0, ZMQ_POLLIN, 0}};
        try {
          zmq::poll(items, 1,
                    std::max(Millis(1), std::min(std::chrono::ceil<Millis>(until - now),
                                                 Millis(options_.heartbeat_interval))));
        } catch (const zmq::error_t&) {
        }
        if (items[0].revents & ZMQ_POLLIN) {
          FinishJob();
          break;
        }
        if (const auto t = Clock::now(); t >= next_heartbeat_) SendHeartbeat(t);
      }
    }
    const bool fresh = !dealer_;  // between reconnects: the coordinator knows no connection
    try {
      if (fresh) dealer_ = MakeDealer(context_, options_.connect, curve_);
    } catch (const zmq::error_t& e) {
      VABS_LOG(Warning) << "cannot reach " << options_.connect << " to hand jobs back: "
                        << e.what();
      return Status::Ok();
    }
    ResendUnacked(Clock::now(), /*all=*/true);
    // A RELEASE counts only from the lease's connection: on a fresh one, a heartbeat naming
    // the leases first re-binds them to it (as after any reconnect), else the coordinator
    // would drop the RELEASE and later count the job lost.
    if (fresh && !leases_.empty()) SendHeartbeat(Clock::now());
    for (const auto& token : leases_) {
      proto::Envelope env;
      env.mutable_release()->set_lease_token(token);
      env.mutable_release()->set_reason(reason);
      env.mutable_release()->set_leaving(true);
      Send(env);
      VABS_LOG(Info) << "handed job lease " << token << " back (" << reason << ")";
    }
    if (leases_.empty()) {
      proto::Envelope env;
      env.mutable_release()->set_reason(reason);  // no lease: just "I am leaving"
      env.mutable_release()->set_leaving(true);
      Send(env);
    }
    leases_.clear();
    dealer_->set(zmq::sockopt::linger, 1000);
    dealer_.reset();  // flushes the last messages within the linger
    return Status::Ok();
  }

  // Sleeps; false if SIGTERM came or the give-up time passed meanwhile.
  bool SleepUnlessTerminated(Millis total) {
    const auto until = Clock::now() + total;
    while (Clock::now() < until) {
      if (Terminating() || GaveUp()) return false;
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
  std::unique_ptr<zmq::socket_t> dealer_;  // null between connections (backoff)
  std::deque<std::string> leases_;  // the running job's first, then the queued ones
  std::map<std::string, Unacked> unacked_;  // by lease token
  std::set<std::string> revoked_;           // running jobs the coordinator revoked
  Clock::time_point last_heard_ = Clock::now();
  Clock::time_point last_contact_ = Clock::now();  // not reset by a reconnect
  Clock::time_point next_heartbeat_ = Clock::now();
  Clock::time_point ready_sent_{};
  bool heard_on_this_connection_ = false;
  // Once a coordinator answered, a silence is an outage, not a key or CURVE mismatch: the
  // hint about keys goes only with a coordinator never heard.
  bool heard_ever_ = false;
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
                          LoadKeyPairFromSecret(options.curve_secret_path));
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
