// The ZAP allow-list handler over real ZeroMQ sockets on tcp://127.0.0.1:* : an allowed worker
// key gets through and gets a reply; an unknown key, a wrong server key or no CURVE gets
// nothing; refusals are counted. Also `vabs keygen`.
#include "coordinator/curve_auth.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/stat.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>
#include <vector>
#include <zmq_addon.hpp>

#include "shared/textproto.h"

namespace vabs::coordinator {
namespace {

using std::chrono::milliseconds;

KeyPair NewKeys() {
  auto keys = GenerateKeyPair();
  VABS_CHECK(keys.ok());
  return *keys;
}

// Polls `pred` until it holds or `timeout` passes (tests may read the clock).
bool WaitFor(const std::function<bool()>& pred, milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(milliseconds(10));
  }
  return pred();
}

// Receives one multipart message within `timeout`, or returns an empty vector.
std::vector<zmq::message_t> RecvWithin(zmq::socket_t& socket, milliseconds timeout) {
  std::vector<zmq::message_t> frames;
  zmq::pollitem_t items[] = {{socket.handle(), 0, ZMQ_POLLIN, 0}};
  zmq::poll(items, 1, timeout);
  if (items[0].revents & ZMQ_POLLIN) {
    (void)zmq::recv_multipart(socket, std::back_inserter(frames));
  }
  return frames;
}

// A coordinator-like ROUTER with CURVE and a ZAP handler allowing `allowed`.
class CurveServer {
 public:
  explicit CurveServer(const AllowList& allowed) : keys_(NewKeys()) {
    auto zap = ZapHandler::Start(context_, allowed);
    VABS_CHECK(zap.ok());
    zap_ = std::move(*zap);
    VABS_CHECK(ConfigureCurveServer(router_, keys_).ok());
    router_.set(zmq::sockopt::linger, 0);
    auto monitor = HandshakeMonitor::Start(context_, router_);
    VABS_CHECK(monitor.ok());
    monitor_ = std::move(*monitor);
    router_.bind("tcp://127.0.0.1:*");
    endpoint_ = router_.get(zmq::sockopt::last_endpoint);
  }

  const KeyPair& keys() const { return keys_; }
  const std::string& endpoint() const { return endpoint_; }
  zmq::socket_t& router() { return router_; }
  ZapHandler& zap() { return *zap_; }
  HandshakeMonitor& monitor() { return *monitor_; }

 private:
  zmq::context_t context_;
  std::unique_ptr<ZapHandler> zap_;
  KeyPair keys_;
  zmq::socket_t router_{context_, zmq::socket_type::router};
  std::unique_ptr<HandshakeMonitor> monitor_;  // after router_: destroyed before it
  std::string endpoint_;
};

class CurveAuthTest : public ::testing::Test {
 protected:
  zmq::socket_t Client(const KeyPair* keys, const std::string& server_public) {
    zmq::socket_t dealer(client_context_, zmq::socket_type::dealer);
    dealer.set(zmq::sockopt::linger, 0);
    if (keys != nullptr) VABS_CHECK(ConfigureCurveClient(dealer, *keys, server_public).ok());
    return dealer;
  }

  zmq::context_t client_context_;
};

TEST_F(CurveAuthTest, AllowedKeyGetsItsMessageThroughAndAReplyBack) {
  const KeyPair worker = NewKeys();
  AllowList allowed;
  allowed.names_by_key[worker.public_key] = "worker-0";
  CurveServer server(allowed);
  zmq::socket_t dealer = Client(&worker, server.keys().public_key);
  dealer.connect(server.endpoint());
  dealer.send(zmq::str_buffer("READY"), zmq::send_flags::none);

  auto frames = RecvWithin(server.router(), milliseconds(5000));
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[1].to_string(), "READY");
  // The ZAP user id travels with every message: the coordinator knows which key spoke.
  EXPECT_EQ(std::string(frames[1].gets("User-Id")), worker.public_key);
  server.router().send(frames[0], zmq::send_flags::sndmore);
  server.router().send(zmq::str_buffer("ASSIGN"), zmq::send_flags::none);

  auto reply = RecvWithin(dealer, milliseconds(5000));
  ASSERT_EQ(reply.size(), 1u);
  EXPECT_EQ(reply[0].to_string(), "ASSIGN");
  EXPECT_EQ(server.zap().accepted(), 1u);
  EXPECT_EQ(server.zap().refused(), 0u);
  EXPECT_TRUE(WaitFor([&] { return server.monitor().succeeded() == 1; }, milliseconds(2000)));
}

TEST_F(CurveAuthTest, UnknownKeyGetsNothingAndTheRefusalIsCounted) {
  const KeyPair worker = NewKeys();
  const KeyPair stranger = NewKeys();
  AllowList allowed;
  allowed.names_by_key[worker.public_key] = "worker-0";
  CurveServer server(allowed);
  zmq::socket_t dealer = Client(&stranger, server.keys().public_key);
  dealer.connect(server.endpoint());
  dealer.send(zmq::str_buffer("READY"), zmq::send_flags::none);

  EXPECT_TRUE(WaitFor([&] { return server.zap().refused() >= 1; }, milliseconds(5000)));
  EXPECT_TRUE(RecvWithin(server.router(), milliseconds(300)).empty());
  EXPECT_EQ(server.zap().accepted(), 0u);
  EXPECT_TRUE(RecvWithin(dealer, milliseconds(100)).empty());
  EXPECT_TRUE(WaitFor([&] { return server.monitor().auth_failures() >= 1; }, milliseconds(2000)));

  // The list can be changed while running: once allowed, the same key gets through.
  allowed.names_by_key[stranger.public_key] = "late";
  server.zap().SetAllowList(allowed);
  zmq::socket_t retry = Client(&stranger, server.keys().public_key);
  retry.connect(server.endpoint());
  retry.send(zmq::str_buffer("READY"), zmq::send_flags::none);
  auto frames = RecvWithin(server.router(), milliseconds(5000));
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[1].to_string(), "READY");
}

TEST_F(CurveAuthTest, ClientWithoutCurveGetsNothing) {
  const KeyPair worker = NewKeys();
  AllowList allowed;
  allowed.names_by_key[worker.public_key] = "worker-0";
  CurveServer server(allowed);
  zmq::socket_t plain = Client(nullptr, "");
  plain.connect(server.endpoint());
  plain.send(zmq::str_buffer("READY"), zmq::send_flags::none);
  // The mechanism mismatch ends the handshake before ZAP: the server never sees a message,
  // and the handshake monitor logs and counts the refusal.
  EXPECT_TRUE(
      WaitFor([&] { return server.monitor().handshake_failures() >= 1; }, milliseconds(5000)));
  EXPECT_TRUE(RecvWithin(server.router(), milliseconds(300)).empty());
  EXPECT_EQ(server.zap().accepted(), 0u);
  EXPECT_EQ(server.monitor().succeeded(), 0u);
}

TEST_F(CurveAuthTest, ClientTrustingAnotherServerKeyGetsNothing) {
  const KeyPair worker = NewKeys();
  AllowList allowed;
  allowed.names_by_key[worker.public_key] = "worker-0";
  CurveServer server(allowed);
  const KeyPair impostor = NewKeys();
  zmq::socket_t dealer = Client(&worker, impostor.public_key);
  dealer.connect(server.endpoint());
  dealer.send(zmq::str_buffer("READY"), zmq::send_flags::none);
  EXPECT_TRUE(
      WaitFor([&] { return server.monitor().handshake_failures() >= 1; }, milliseconds(5000)));
  EXPECT_TRUE(RecvWithin(server.router(), milliseconds(300)).empty());
  EXPECT_EQ(server.zap().accepted(), 0u);
}

TEST_F(CurveAuthTest, NullMechanismIsRefusedWhenCurveIsRequired) {
  // A socket of the handler's context with a ZAP domain but no CURVE: ZAP sees NULL.
  zmq::context_t context;
  auto zap = ZapHandler::Start(context, AllowList());
  ASSERT_TRUE(zap.ok());
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  router.set(zmq::sockopt::zap_domain, kZapDomain);
  router.bind("tcp://127.0.0.1:*");
  zmq::socket_t plain = Client(nullptr, "");
  plain.connect(router.get(zmq::sockopt::last_endpoint));
  plain.send(zmq::str_buffer("READY"), zmq::send_flags::none);
  EXPECT_TRUE(WaitFor([&] { return (*zap)->refused() >= 1; }, milliseconds(5000)));
  EXPECT_TRUE(RecvWithin(router, milliseconds(300)).empty());
}

TEST(ZapHandlerTest, SecondHandlerOnOneContextIsAlreadyExists) {
  zmq::context_t context;
  auto first = ZapHandler::Start(context, AllowList());
  ASSERT_TRUE(first.ok());
  auto second = ZapHandler::Start(context, AllowList());
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kAlreadyExists);
}

TEST(KeyPairTest, GeneratedPairsAreValidDistinctAndChecked) {
  const KeyPair a = NewKeys();
  const KeyPair b = NewKeys();
  EXPECT_NE(a.public_key, b.public_key);
  EXPECT_TRUE(CheckKeyPair(a).ok());
  EXPECT_EQ(CheckKeyPair(KeyPair{a.public_key, b.secret_key}).code(), StatusCode::kInvalidArgument);
  zmq::context_t context;
  zmq::socket_t socket(context, zmq::socket_type::router);
  EXPECT_FALSE(ConfigureCurveServer(socket, KeyPair{a.public_key, "bad"}).ok());
  EXPECT_FALSE(ConfigureCurveClient(socket, a, "not a key").ok());
}

TEST(KeygenCommandTest, WritesALoadablePairAndRefusesToOverwrite) {
  char tmpl[] = "/tmp/vabs_keygen_XXXXXX";
  ASSERT_NE(mkdtemp(tmpl), nullptr);
  const std::string dir = tmpl;
  const std::string out = dir + "/keys";
  const std::string allow = dir + "/allowed_workers";
  std::vector<std::string> args = {"vabs keygen", "--out",        out,  "--name",
                                   "worker-0",    "--allow-list", allow};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  EXPECT_EQ(RunKeygen(static_cast<int>(argv.size()), argv.data()), 0);

  auto keys = LoadKeyPair(out, "worker-0");
  ASSERT_TRUE(keys.ok()) << keys.status().ToString();
  EXPECT_TRUE(CheckKeyPair(*keys).ok());
  auto from_secret = LoadKeyPairFromSecret(SecretKeyPath(out, "worker-0"));
  ASSERT_TRUE(from_secret.ok()) << from_secret.status().ToString();
  EXPECT_EQ(from_secret->public_key, keys->public_key);
  EXPECT_EQ(LoadKeyPairFromSecret(PublicKeyPath(out, "worker-0")).status().code(),
            StatusCode::kCorruption);
  auto list = LoadAllowList(allow);
  ASSERT_TRUE(list.ok()) << list.status().ToString();
  EXPECT_TRUE(list->Contains(keys->public_key));
  struct stat st;
  ASSERT_EQ(stat(SecretKeyPath(out, "worker-0").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);

  EXPECT_EQ(RunKeygen(static_cast<int>(argv.size()), argv.data()), 2);  // exists, no --force
  std::vector<std::string> missing = {"vabs keygen"};
  std::vector<char*> argv2 = {missing[0].data()};
  EXPECT_EQ(RunKeygen(1, argv2.data()), 2);  // --out is required
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vabs::coordinator

namespace vabs::coordinator {
namespace {

TEST(HandshakeMonitorTest, StopsCleanlyWhetherTheSocketIsOpenOrClosed) {
  zmq::context_t context;
  zmq::socket_t open_socket(context, zmq::socket_type::router);
  zmq::socket_t closed_socket(context, zmq::socket_type::router);
  {
    auto a = HandshakeMonitor::Start(context, open_socket);
    auto b = HandshakeMonitor::Start(context, closed_socket);
    ASSERT_TRUE(a.ok() && b.ok());
    closed_socket.close();
  }  // both destructors return: neither thread is left waiting
  open_socket.close();
  SUCCEED();
}

}  // namespace
}  // namespace vabs::coordinator

namespace vabs::coordinator {
namespace {

// The file-based setup `vabs coordinator --curve-secret --allow-list` and `vabs worker
// --curve-secret --server-key` use, from `vabs keygen` output.
class CurveFilesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/vabs_curve_files_XXXXXX";
    VABS_CHECK(mkdtemp(tmpl) != nullptr);
    dir_ = tmpl;
    Keygen("coordinator", "");
    Keygen("worker", allow_list());
    Keygen("stranger", "");
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  void Keygen(const std::string& name, const std::string& allow) {
    std::vector<std::string> args = {"vabs keygen", "--out", dir_, "--name", name};
    if (!allow.empty()) args.insert(args.end(), {"--allow-list", allow});
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    VABS_CHECK(RunKeygen(static_cast<int>(argv.size()), argv.data()) == 0);
  }
  std::string allow_list() const { return dir_ + "/allowed_workers"; }
  std::string secret(const std::string& name) const { return SecretKeyPath(dir_, name); }
  std::string pub(const std::string& name) const { return PublicKeyPath(dir_, name); }

  // Sends READY from a DEALER set up from `name`'s files; true if the server received it.
  bool GetsThrough(zmq::socket_t& router, const std::string& endpoint, const std::string& name) {
    zmq::socket_t dealer(client_context_, zmq::socket_type::dealer);
    dealer.set(zmq::sockopt::linger, 0);
    VABS_CHECK(ConfigureCurveClientFromFiles(dealer, secret(name), pub("coordinator")).ok());
    dealer.connect(endpoint);
    dealer.send(zmq::str_buffer("READY"), zmq::send_flags::none);
    return RecvWithin(router, milliseconds(1500)).size() == 2;
  }

  std::string dir_;
  zmq::context_t client_context_;
};

TEST_F(CurveFilesTest, ServerAndClientFromKeygenFilesAdmitOnlyListedKeys) {
  zmq::context_t context;
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  auto auth = CurveServerAuth::Start(context, router, secret("coordinator"), allow_list());
  ASSERT_TRUE(auth.ok()) << auth.status().ToString();
  router.bind("tcp://127.0.0.1:*");
  const std::string endpoint = router.get(zmq::sockopt::last_endpoint);
  EXPECT_EQ((*auth)->public_key(), *LoadPublicKey(pub("coordinator")));

  EXPECT_TRUE(GetsThrough(router, endpoint, "worker"));
  EXPECT_FALSE(GetsThrough(router, endpoint, "stranger"));
  EXPECT_GE((*auth)->zap().refused(), 1u);

  // Listing the stranger's key and reloading admits it; a broken file keeps the old list.
  ASSERT_TRUE(AppendToAllowList(allow_list(), *LoadPublicKey(pub("stranger")), "late").ok());
  ASSERT_TRUE((*auth)->ReloadAllowList().ok());
  EXPECT_TRUE(GetsThrough(router, endpoint, "stranger"));
  ASSERT_TRUE(WriteFileAtomic(allow_list(), "not a key\n").ok());
  EXPECT_EQ((*auth)->ReloadAllowList().code(), StatusCode::kCorruption);
  EXPECT_EQ((*auth)->zap().allowed_count(), 2u);
  auth->reset();  // the monitor goes before the socket
}

TEST_F(CurveFilesTest, MissingOrWrongFilesAreErrorsNamingThem) {
  zmq::context_t context;
  zmq::socket_t router(context, zmq::socket_type::router);
  auto no_secret = CurveServerAuth::Start(context, router, dir_ + "/nope.secret", allow_list());
  EXPECT_EQ(no_secret.status().code(), StatusCode::kNotFound);
  EXPECT_NE(no_secret.status().message().find("nope.secret"), std::string::npos);
  auto no_list = CurveServerAuth::Start(context, router, secret("coordinator"), dir_ + "/none");
  EXPECT_EQ(no_list.status().code(), StatusCode::kNotFound);
  // A public key file where the secret belongs.
  auto swapped = CurveServerAuth::Start(context, router, pub("coordinator"), allow_list());
  EXPECT_EQ(swapped.status().code(), StatusCode::kCorruption);

  zmq::socket_t dealer(context, zmq::socket_type::dealer);
  EXPECT_EQ(ConfigureCurveClientFromFiles(dealer, secret("worker"), secret("coordinator")).code(),
            StatusCode::kCorruption);
  EXPECT_EQ(ConfigureCurveClientFromFiles(dealer, dir_ + "/x.secret", pub("coordinator")).code(),
            StatusCode::kNotFound);
}

}  // namespace
}  // namespace vabs::coordinator
