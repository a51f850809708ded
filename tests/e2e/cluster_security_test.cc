// End-to-end tests of the cluster hardening with real `vabs` processes on loopback:
// CURVE with an allow-list admits only the allowed worker; a flooding peer is dropped while
// the study completes; both sides drop a peer that sends a frame over ZMQ_MAXMSGSIZE.
#include <gtest/gtest.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "results/db.h"
#include "shared/curve_keys.h"
#include "shared/wire.h"
#include "tests/e2e/process.h"

namespace vabs::testing {
namespace {

int64_t QueryInt(const std::string& db_path, const std::string& sql) {
  results::OpenOptions ro;
  ro.read_only = true;
  auto db = results::Db::Open(db_path, ro);
  if (!db.ok()) return -1;
  auto v = (*db)->QueryInt(sql);
  return v.ok() ? *v : -1;
}

// collect_control, 2 x train_policy, 4 x evaluate: 7 synthetic jobs.
std::string SleepStudy(const std::string& name, int sleep_ms) {
  return "name: \"" + name +
         "\"\nseed: 7\n"
         "collect { town: \"Town01\" weathers: [1, 3] control_frames: 100 }\n"
         "evaluate { town: \"Town02\" weathers: [10, 14] routes: 5 repetitions: 1 }\n"
         "densities: [EMPTY, DENSE]\ntraining_seeds: [1, 2]\n"
         "policy { iterations: 10 batch: 4 }\n"
         "variant { name: \"rgb\" rgb {} }\n"
         "synthetic { kind: SLEEP sleep_ms: " +
         std::to_string(sleep_ms) + " }\n";
}

const std::vector<std::string> kFast = {"--heartbeat-ms", "200", "--liveness", "3"};
const std::vector<std::string> kFastCoordinator = {"--heartbeat-ms", "200", "--liveness", "3",
                                                   "--linger", "0"};

std::vector<std::string> Concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

void Keygen(const TempDir& dir, const std::string& name, bool allow) {
  std::vector<std::string> args = {"keygen", "--out", dir / "keys", "--name", name};
  if (allow) args.insert(args.end(), {"--allow-list", dir / "keys/allowed"});
  Process p(args, dir / ("keygen-" + name + ".out"));
  ASSERT_EQ(p.Wait(), 0) << p.err();
}

// The last line of a --json summary.
nlohmann::json Summary(const Process& p) {
  std::string out = p.out();
  while (!out.empty() && out.back() == '\n') out.pop_back();
  const auto nl = out.rfind('\n');
  return nlohmann::json::parse(nl == std::string::npos ? out : out.substr(nl + 1), nullptr, false);
}

// Watches one socket for a disconnect (cppzmq's monitor, polled from the test thread).
class DisconnectWatch : public zmq::monitor_t {
 public:
  void on_event_disconnected(const zmq_event_t&, const char*) override { disconnected = true; }
  bool disconnected = false;
};

TEST(ClusterSecurity, CurveAdmitsOnlyAllowListedWorkers) {
  TempDir dir;
  Keygen(dir, "coordinator", false);
  Keygen(dir, "worker-a", true);
  Keygen(dir, "worker-b", false);  // valid key, not on the allow-list
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SleepStudy("curve", 50));
  const std::string db = dir / "study.db";
  // A non-loopback bind without CURVE is refused, naming the way out.
  Process open_bind({"coordinator", spec, "--db", dir / "open.db", "--bind", "tcp://0.0.0.0:*"},
                    dir / "open.out");
  EXPECT_EQ(open_bind.Wait(), 2);
  EXPECT_NE(open_bind.err().find("--curve-secret"), std::string::npos) << open_bind.err();
  Process half({"coordinator", spec, "--db", dir / "half.db", "--curve-secret",
                dir / "keys/coordinator.secret"},
               dir / "half.out");
  EXPECT_EQ(half.Wait(), 2);

  Process coordinator(
      Concat({"coordinator", spec, "--db", db, "--bind", "tcp://0.0.0.0:*", "--endpoint-file",
              dir / "ep", "--curve-secret", dir / "keys/coordinator.secret", "--allow-list",
              dir / "keys/allowed", "--json"},
             kFastCoordinator),
      dir / "coordinator.out");
  std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  ep = "tcp://127.0.0.1" + ep.substr(ep.rfind(':'));
  const std::vector<std::string> server_key = {"--server-key", dir / "keys/coordinator.pub"};
  Process b(Concat(Concat({"worker", "--connect", ep, "--id", "worker-b", "--curve-secret",
                           dir / "keys/worker-b.secret"},
                          server_key),
                   kFast),
            dir / "b.out");
  Process c(Concat({"worker", "--connect", ep, "--id", "worker-c"}, kFast), dir / "c.out");
  // Let B and C try first, so a job would be theirs if they were admitted.
  ASSERT_TRUE(WaitFor([&] {
    const std::string log = coordinator.err();
    return log.find("not on the allow-list") != std::string::npos &&
           log.find("refused a connection") != std::string::npos;
  })) << coordinator.err();
  Process a(Concat(Concat({"worker", "--connect", ep, "--id", "worker-a", "--curve-secret",
                           dir / "keys/worker-a.secret"},
                          server_key),
                   kFast),
            dir / "a.out");

  ASSERT_EQ(coordinator.Wait(std::chrono::seconds(30)), 0) << coordinator.err();
  EXPECT_EQ(a.Wait(std::chrono::seconds(5)), 0) << a.err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE state = 'done'"), 7);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE worker = 'worker-a'"), 7);
  for (const char* w : {"worker-b", "worker-c"}) {
    EXPECT_EQ(QueryInt(db, std::string("SELECT count(*) FROM jobs WHERE worker = '") + w + "'"), 0);
    EXPECT_EQ(
        QueryInt(db, std::string("SELECT count(*) FROM job_attempts WHERE worker = '") + w + "'"),
        0);
  }
  const nlohmann::json summary = Summary(coordinator);
  ASSERT_TRUE(summary.is_object()) << coordinator.out();
  EXPECT_EQ(summary["curve"]["accepted"].get<int64_t>(), 1);
  EXPECT_GE(summary["curve"]["refused"].get<int64_t>(), 1);  // B's key
  // C (no CURVE) fails before or at ZAP, depending on who notices the mismatch first.
  EXPECT_GE(summary["curve"]["handshake_failures"].get<int64_t>() +
                summary["curve"]["refused"].get<int64_t>(),
            2);
}

// A key added to the allow-list file counts after SIGHUP, without a restart (and SIGHUP no
// longer ends the coordinator).
TEST(ClusterSecurity, SighupReloadsTheAllowList) {
  TempDir dir;
  Keygen(dir, "coordinator", false);
  Keygen(dir, "worker-a", true);
  Keygen(dir, "late", false);
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SleepStudy("sighup", 20));
  const std::string db = dir / "study.db";
  Process coordinator(
      Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*", "--endpoint-file",
              dir / "ep", "--curve-secret", dir / "keys/coordinator.secret", "--allow-list",
              dir / "keys/allowed"},
             kFastCoordinator),
      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  ASSERT_FALSE(ep.empty()) << coordinator.err();
  Process late(Concat({"worker", "--connect", ep, "--id", "late", "--curve-secret",
                       dir / "keys/late.secret", "--server-key", dir / "keys/coordinator.pub",
                       "--reconnect-max-ms", "400"},
                      kFast),
               dir / "late.out");
  ASSERT_TRUE(WaitFor([&] {
    return coordinator.err().find("not on the allow-list") != std::string::npos;
  })) << coordinator.err();
  auto pub = LoadPublicKey(dir / "keys/late.pub");
  ASSERT_TRUE(pub.ok()) << pub.status().ToString();
  ASSERT_TRUE(AppendToAllowList(dir / "keys/allowed", *pub, "late").ok());
  coordinator.Signal(SIGHUP);
  ASSERT_EQ(coordinator.Wait(std::chrono::seconds(30)), 0) << coordinator.err();
  EXPECT_NE(coordinator.err().find("reloaded"), std::string::npos) << coordinator.err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE worker = 'late' AND state = 'done'"), 7);
  EXPECT_EQ(late.Wait(std::chrono::seconds(10)), 0) << late.err();
}

TEST(ClusterSecurity, FloodingPeerIsDroppedAndTheStudyCompletes) {
  TempDir dir;
  const std::string spec = dir / "study.textproto";
  WriteText(spec, SleepStudy("flood", 100));
  const std::string db = dir / "study.db";
  Process coordinator(Concat({"coordinator", spec, "--db", db, "--bind", "tcp://127.0.0.1:*",
                              "--endpoint-file", dir / "ep", "--json"},
                             kFastCoordinator),
                      dir / "coordinator.out");
  const std::string ep = WaitForEndpoint(dir / "ep");
  Process good(Concat({"worker", "--connect", ep, "--id", "good"}, kFast), dir / "good.out");

  zmq::context_t context;
  zmq::socket_t evil(context, zmq::socket_type::dealer);
  evil.set(zmq::sockopt::linger, 0);
  evil.connect(ep);
  for (int i = 0; i < 2000; ++i) evil.send(zmq::str_buffer("\x01garbage"), zmq::send_flags::none);
  // Dropped with a Reject after the 32nd; the rest are ignored unread.
  zmq::pollitem_t items[] = {{evil.handle(), 0, ZMQ_POLLIN, 0}};
  std::string reason;
  for (int i = 0; i < 50 && reason.empty(); ++i) {
    zmq::poll(items, 1, std::chrono::milliseconds(100));
    zmq::message_t msg;
    while (evil.recv(msg, zmq::recv_flags::dontwait)) {
      auto env = DecodeEnvelope(msg.to_string_view());
      if (env.ok() && env->has_reject()) reason = env->reject().reason();
    }
  }
  EXPECT_NE(reason.find("malformed"), std::string::npos) << reason;

  // A frame over ZMQ_MAXMSGSIZE: the coordinator hangs up on that peer.
  zmq::socket_t huge(context, zmq::socket_type::dealer);
  huge.set(zmq::sockopt::linger, 0);
  DisconnectWatch watch;
  watch.init(huge, "inproc://huge-monitor", ZMQ_EVENT_DISCONNECTED);
  huge.connect(ep);
  huge.send(zmq::buffer(std::string(kMaxFrameBytes + 1, 'x')), zmq::send_flags::none);
  for (int i = 0; i < 100 && !watch.disconnected; ++i) watch.check_event(100);
  EXPECT_TRUE(watch.disconnected);
  watch.abort();

  ASSERT_EQ(coordinator.Wait(std::chrono::seconds(30)), 0) << coordinator.err();
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE state = 'done'"), 7);
  EXPECT_EQ(QueryInt(db, "SELECT count(*) FROM jobs WHERE worker = 'good'"), 7);
  const nlohmann::json summary = Summary(coordinator);
  ASSERT_TRUE(summary.is_object()) << coordinator.out();
  EXPECT_EQ(summary["peers_banned"].get<int64_t>(), 1);
  const std::string log = coordinator.err();
  EXPECT_NE(log.find("dropped peer"), std::string::npos) << log;
  // The flood is counted, and the log stays short (first few, then every 1000th).
  EXPECT_GE(QueryInt(db, "SELECT sum(count) FROM protocol_events"), 1000);
  EXPECT_LT(std::count(log.begin(), log.end(), '\n'), 60) << log;
}

TEST(ClusterSecurity, WorkerHangsUpOnAFrameOverItsMaximumSize) {
  TempDir dir;
  zmq::context_t context;
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  DisconnectWatch watch;
  watch.init(router, "inproc://router-monitor", ZMQ_EVENT_DISCONNECTED);
  router.bind("tcp://127.0.0.1:*");
  const std::string ep = router.get(zmq::sockopt::last_endpoint);
  Process worker(Concat({"worker", "--connect", ep, "--id", "w"}, kFast), dir / "w.out");
  std::vector<zmq::message_t> ready;
  zmq::pollitem_t items[] = {{router.handle(), 0, ZMQ_POLLIN, 0}};
  ASSERT_EQ(zmq::poll(items, 1, std::chrono::seconds(10)), 1);
  ASSERT_TRUE(zmq::recv_multipart(router, std::back_inserter(ready)));
  ASSERT_EQ(ready.size(), 2u);
  router.send(ready[0], zmq::send_flags::sndmore);
  router.send(zmq::buffer(std::string(kMaxFrameBytes + 1, 'x')), zmq::send_flags::none);
  for (int i = 0; i < 100 && !watch.disconnected; ++i) watch.check_event(100);
  EXPECT_TRUE(watch.disconnected);
  watch.abort();
  worker.Signal(SIGTERM);
  EXPECT_EQ(worker.Wait(std::chrono::seconds(10)), 0) << worker.err();
}

}  // namespace
}  // namespace vabs::testing
