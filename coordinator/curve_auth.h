// CURVE security for the coordinator socket (docs/design.md): key generation, socket setup, and a
// ZAP handler (ZeroMQ RFC 27) that admits only workers whose public key is on an allow-list.
// This file is the adapter where raw zmq_* calls are allowed.
//
// Order matters: start the ZapHandler on a context *before* binding a CURVE server socket of
// that context. Without a ZAP handler libzmq admits every CURVE client.
//
//   zmq::context_t ctx;
//   auto zap = ZapHandler::Start(ctx, allow_list);        // binds inproc://zeromq.zap.01
//   zmq::socket_t router(ctx, zmq::socket_type::router);
//   VABS_RETURN_IF_ERROR(ConfigureCurveServer(router, server_keys));
//   router.bind("tcp://0.0.0.0:5555");
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "shared/curve_client.h"
#include "shared/curve_keys.h"
#include "shared/status.h"

namespace vabs::coordinator {

// The ZAP domain ConfigureCurveServer sets; the handler answers requests of any domain.
inline constexpr char kZapDomain[] = "vabs";

// The key functions and the client half live in shared/curve_client.h (the worker uses them
// without linking the coordinator); named here too for the coordinator's callers.
using vabs::CheckKeyPair;
using vabs::ConfigureCurveClient;
using vabs::ConfigureCurveClientFromFiles;
using vabs::DerivePublicKey;
using vabs::GenerateKeyPair;
using vabs::LoadKeyPairFromSecret;

// Makes `socket` a CURVE server with `server` keys and the ZAP domain kZapDomain. Call before
// bind. InvalidArgument on a malformed key pair; Internal if libzmq refuses the options.
Status ConfigureCurveServer(zmq::socket_t& socket, const KeyPair& server);

// Answers ZAP requests on a context from its own thread: mechanism CURVE with a public key on
// the allow-list gets 200 (user id = the Z85 key), everything else gets 400 and one warning
// log line naming the peer address and why; NULL and PLAIN are refused when CURVE is
// required (the default). The handler is thread-safe: the counters and the allow-list may be
// read or replaced from any thread while it runs.
class ZapHandler {
 public:
  struct Options {
    // Refuse NULL and PLAIN (a socket with a ZAP domain but no CURVE). Local mode, which
    // stays on plain loopback, does not start a handler at all.
    bool require_curve = true;
  };

  // Binds inproc://zeromq.zap.01 on `context` and starts the thread. AlreadyExists if another
  // handler is bound on that context; Internal on other ZeroMQ errors. `context` must outlive
  // the handler.
  static Result<std::unique_ptr<ZapHandler>> Start(zmq::context_t& context, AllowList allowed,
                                                   Options options);
  static Result<std::unique_ptr<ZapHandler>> Start(zmq::context_t& context, AllowList allowed) {
    return Start(context, std::move(allowed), Options());
  }

  // Stops the thread (within one poll interval, 100 ms) and unbinds.
  ~ZapHandler();
  ZapHandler(const ZapHandler&) = delete;
  ZapHandler& operator=(const ZapHandler&) = delete;

  // Requests answered 200 / answered 400 / malformed (not RFC 27, answered 500 if possible).
  uint64_t accepted() const { return accepted_.load(); }
  uint64_t refused() const { return refused_.load(); }
  uint64_t malformed() const { return malformed_.load(); }

  // Replaces the allow-list (e.g. after the file was edited); later handshakes see it.
  void SetAllowList(AllowList allowed);
  size_t allowed_count() const;

 private:
  ZapHandler(zmq::socket_t socket, AllowList allowed, Options options);
  void Loop();
  // Handles one request; returns false if the request was not RFC 27 ZAP.
  bool HandleRequest();
  bool IsAllowed(const std::string& public_key_z85, std::string* name) const;

  zmq::socket_t socket_;  // REP, owned by the thread once it runs
  const Options options_;
  mutable std::mutex mu_;
  AllowList allowed_;  // guarded by mu_
  std::atomic<bool> stop_{false};
  std::atomic<uint64_t> accepted_{0};
  std::atomic<uint64_t> refused_{0};
  std::atomic<uint64_t> malformed_{0};
  std::thread thread_;
};

// Watches a CURVE server socket's handshakes (zmq_socket_monitor) from its own thread, and logs
// and counts the refusals that never reach ZAP: a peer without CURVE (mechanism mismatch, or
// it hangs up), one that does not trust this server's public key (a CURVE handshake that does
// not decrypt), garbage. ZAP refusals
// are counted as auth failures (ZapHandler already logged them). Thread-safe counters.
//
// Lifetime: create it from the thread that owns `socket`, before bind, and destroy it from
// that thread before the socket object is destroyed (declare it after the socket). The
// socket may already be closed by then.
class HandshakeMonitor {
 public:
  static Result<std::unique_ptr<HandshakeMonitor>> Start(zmq::context_t& context,
                                                         zmq::socket_t& socket);
  ~HandshakeMonitor();
  HandshakeMonitor(const HandshakeMonitor&) = delete;
  HandshakeMonitor& operator=(const HandshakeMonitor&) = delete;

  // Handshakes that failed before ZAP (no CURVE, wrong server key, garbage), each logged.
  uint64_t handshake_failures() const { return handshake_failures_.load(); }
  // Handshakes ZAP refused (unknown key).
  uint64_t auth_failures() const { return auth_failures_.load(); }
  uint64_t succeeded() const { return succeeded_.load(); }

 private:
  HandshakeMonitor(zmq::socket_t* socket, zmq::socket_t pair);
  void Loop();

  zmq::socket_t* const socket_;  // the watched socket, owned by the caller
  zmq::socket_t pair_;           // receives the events; used by the thread only
  std::atomic<uint64_t> handshake_failures_{0};
  std::atomic<uint64_t> auth_failures_{0};
  std::atomic<uint64_t> succeeded_{0};
  std::thread thread_;
};

// The whole CURVE setup of a server socket from files, which is what `vabs coordinator
// --curve-secret FILE --allow-list FILE` needs: loads the key pair from its secret file and the
// allow-list, starts the ZapHandler and a HandshakeMonitor, and configures the socket. Call
// before bind, from the socket's thread; declare it after the socket (the monitor's rule).
class CurveServerAuth {
 public:
  // NotFound / Corruption naming the file when a key file or the allow-list is missing or bad;
  // AlreadyExists if the context already has a ZAP handler.
  static Result<std::unique_ptr<CurveServerAuth>> Start(zmq::context_t& context,
                                                        zmq::socket_t& socket,
                                                        const std::string& secret_path,
                                                        const std::string& allow_list_path);

  const std::string& public_key() const { return public_key_; }
  ZapHandler& zap() { return *zap_; }
  HandshakeMonitor& monitor() { return *monitor_; }

  // Re-reads the allow-list file (say on SIGHUP). On error the old list stays in force.
  Status ReloadAllowList();

 private:
  CurveServerAuth() = default;
  std::string public_key_;
  std::string allow_list_path_;
  std::unique_ptr<ZapHandler> zap_;
  std::unique_ptr<HandshakeMonitor> monitor_;
};

// `vabs keygen --out DIR [--name NAME] [--allow-list FILE] [--force] [--json]`: writes
// DIR/NAME.pub and DIR/NAME.secret (0600); with --allow-list also appends the public key to
// FILE. Returns the process exit code (0 ok, 2 bad usage, 1 failure).
int RunKeygen(int argc, char** argv);

}  // namespace vabs::coordinator
