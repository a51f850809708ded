// CURVE key generation, socket setup and the ZAP allow-list handler (RFC 27), plus
// `vabs keygen`. The only file of the coordinator that makes raw zmq_* calls.
#include "coordinator/curve_auth.h"

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>
#include <zmq_addon.hpp>

#include "shared/log.h"
#include "shared/command_line.h"

namespace vabs::coordinator {
namespace {

constexpr char kZapEndpoint[] = "inproc://zeromq.zap.01";
constexpr char kZapVersion[] = "1.0";
constexpr std::chrono::milliseconds kZapPollInterval(100);

// Refusals repeat at the peer's reconnect rate (10/s): log the 1st, 2nd, 4th, 8th ... only.
bool ShouldLog(uint64_t count) { return (count & (count - 1)) == 0; }

std::string Printable(const std::string& s) {
  std::string out;
  for (char c : s) out.push_back(std::isprint(static_cast<unsigned char>(c)) ? c : '?');
  return out;
}

}  // namespace

Status ConfigureCurveServer(zmq::socket_t& socket, const KeyPair& server) {
  VABS_RETURN_IF_ERROR(CheckKeyPair(server).WithContext("coordinator CURVE keys"));
  try {
    socket.set(zmq::sockopt::curve_server, true);
    socket.set(zmq::sockopt::curve_secretkey, server.secret_key);
    socket.set(zmq::sockopt::zap_domain, kZapDomain);
  } catch (const zmq::error_t& e) {
    return Status::Internal(std::string("setting CURVE server options: ") + e.what());
  }
  return Status::Ok();
}

Result<std::unique_ptr<ZapHandler>> ZapHandler::Start(zmq::context_t& context, AllowList allowed,
                                                      Options options) {
  try {
    zmq::socket_t socket(context, zmq::socket_type::rep);
    socket.set(zmq::sockopt::linger, 0);
    socket.bind(kZapEndpoint);
    return std::unique_ptr<ZapHandler>(
        new ZapHandler(std::move(socket), std::move(allowed), options));
  } catch (const zmq::error_t& e) {
    if (e.num() == EADDRINUSE) {
      return Status::AlreadyExists("a ZAP handler is already bound on this context");
    }
    return Status::Internal(std::string("starting the ZAP handler: ") + e.what());
  }
}

ZapHandler::ZapHandler(zmq::socket_t socket, AllowList allowed, Options options)
    : socket_(std::move(socket)), options_(options), allowed_(std::move(allowed)) {
  thread_ = std::thread([this] { Loop(); });
}

ZapHandler::~ZapHandler() {
  stop_ = true;
  thread_.join();
  socket_.close();
}

void ZapHandler::SetAllowList(AllowList allowed) {
  std::lock_guard<std::mutex> lock(mu_);
  allowed_ = std::move(allowed);
}

size_t ZapHandler::allowed_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  return allowed_.size();
}

bool ZapHandler::IsAllowed(const std::string& public_key_z85, std::string* name) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = allowed_.names_by_key.find(public_key_z85);
  if (it == allowed_.names_by_key.end()) return false;
  *name = it->second;
  return true;
}

void ZapHandler::Loop() {
  while (!stop_) {
    try {
      zmq::pollitem_t items[] = {{socket_.handle(), 0, ZMQ_POLLIN, 0}};
      zmq::poll(items, 1, kZapPollInterval);
      if ((items[0].revents & ZMQ_POLLIN) && !HandleRequest()) ++malformed_;
    } catch (const zmq::error_t& e) {
      if (e.num() == ETERM) break;  // context shutting down: let it finish
      VABS_LOG(Error) << "ZAP handler: " << e.what();
    }
  }
  // Closing here, on the owning thread, lets a terminating context complete.
  socket_.close();
}

bool ZapHandler::HandleRequest() {
  std::vector<zmq::message_t> request;
  if (!zmq::recv_multipart(socket_, std::back_inserter(request), zmq::recv_flags::dontwait)) {
    return true;  // spurious wake-up
  }
  // RFC 27: version, request id, domain, address, identity, mechanism, credentials...
  std::string request_id = request.size() > 1 ? request[1].to_string() : "";
  auto reply = [&](const char* code, const std::string& text, const std::string& user_id) {
    std::vector<zmq::message_t> frames;
    frames.emplace_back(std::string(kZapVersion));
    frames.emplace_back(request_id);
    frames.emplace_back(std::string(code));
    frames.emplace_back(text);
    frames.emplace_back(user_id);
    frames.emplace_back();  // metadata: none
    zmq::send_multipart(socket_, frames);
  };
  if (request.size() < 6 || request[0].to_string() != kZapVersion) {
    VABS_LOG(Error) << "ZAP handler: malformed request with " << request.size() << " frames";
    reply("500", "malformed ZAP request", "");
    return false;
  }
  const std::string address = request[3].to_string();
  const std::string mechanism = request[5].to_string();
  if (mechanism == "CURVE") {
    if (request.size() != 7 || request[6].size() != 32) {
      reply("500", "malformed CURVE credentials", "");
      return false;
    }
    auto key = EncodeZ85Key(request[6].to_string());
    VABS_CHECK(key.ok());  // 32 bytes always encode
    std::string name;
    if (IsAllowed(*key, &name)) {
      ++accepted_;
      VABS_LOG(Debug) << "accepted CURVE worker key " << *key << " (" << name << ") from "
                      << address;
      reply("200", "OK", *key);
      return true;
    }
    const uint64_t n = ++refused_;
    if (ShouldLog(n)) {
      VABS_LOG(Warning) << "refused a worker from " << address << ": CURVE public key " << *key
                        << " is not on the allow-list (add its .pub line to the allow-list) [" << n
                        << " refusals so far]";
    }
    reply("400", "public key not on the allow-list", "");
    return true;
  }
  if (options_.require_curve) {
    const uint64_t n = ++refused_;
    if (ShouldLog(n)) {
      VABS_LOG(Warning) << "refused a peer from " << address << ": mechanism "
                        << Printable(mechanism) << ", but this socket requires CURVE [" << n
                        << " refusals so far]";
    }
    reply("400", "CURVE required", "");
    return true;
  }
  ++accepted_;
  reply("200", "OK", "");
  return true;
}

Result<std::unique_ptr<HandshakeMonitor>> HandshakeMonitor::Start(zmq::context_t& context,
                                                                  zmq::socket_t& socket) {
  char endpoint[64];
  std::snprintf(endpoint, sizeof(endpoint), "inproc://vabs-handshake-monitor-%p", socket.handle());
  constexpr int kEvents = ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL |
                          ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH |
                          ZMQ_EVENT_HANDSHAKE_SUCCEEDED | ZMQ_EVENT_MONITOR_STOPPED;
  if (zmq_socket_monitor(socket.handle(), endpoint, kEvents) != 0) {
    return Status::Internal(std::string("zmq_socket_monitor: ") + zmq_strerror(zmq_errno()));
  }
  try {
    zmq::socket_t pair(context, zmq::socket_type::pair);
    pair.connect(endpoint);
    return std::unique_ptr<HandshakeMonitor>(new HandshakeMonitor(&socket, std::move(pair)));
  } catch (const zmq::error_t& e) {
    zmq_socket_monitor(socket.handle(), nullptr, 0);
    return Status::Internal(std::string("connecting the handshake monitor: ") + e.what());
  }
}

HandshakeMonitor::HandshakeMonitor(zmq::socket_t* socket, zmq::socket_t pair)
    : socket_(socket), pair_(std::move(pair)) {
  thread_ = std::thread([this] { Loop(); });
}

HandshakeMonitor::~HandshakeMonitor() {
  // Stopping the monitor makes libzmq send MONITOR_STOPPED, which ends the thread; a closed
  // socket has sent it already. The thread must read until then: libzmq blocks sending
  // events to a monitor nobody reads.
  if (socket_->handle() != nullptr) zmq_socket_monitor(socket_->handle(), nullptr, 0);
  thread_.join();
  pair_.close();
}

void HandshakeMonitor::Loop() {
  while (true) {
    std::vector<zmq::message_t> frames;
    try {
      if (!zmq::recv_multipart(pair_, std::back_inserter(frames))) continue;
    } catch (const zmq::error_t& e) {
      break;  // context terminated
    }
    // Monitor format v1: [u16 event, u32 value] then the endpoint.
    if (frames.size() != 2 || frames[0].size() != 6) continue;
    uint16_t event;
    uint32_t value;
    std::memcpy(&event, frames[0].data(), sizeof(event));
    std::memcpy(&value, static_cast<const char*>(frames[0].data()) + 2, sizeof(value));
    const std::string endpoint = frames[1].to_string();
    if (event == ZMQ_EVENT_MONITOR_STOPPED) break;
    if (event == ZMQ_EVENT_HANDSHAKE_SUCCEEDED) {
      ++succeeded_;
      continue;
    }
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
      ++auth_failures_;  // ZapHandler logged why
      continue;
    }
    const uint64_t n = ++handshake_failures_;
    if (!ShouldLog(n)) continue;
    // Which side notices a mechanism mismatch first is a race: the server may see the
    // mismatch itself, or only the peer hanging up (no detail, errno).
    std::string why;
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) {
      why = std::string("the peer hung up during the handshake (") + zmq_strerror(value) +
            "): is it a worker without --curve-secret?";
    } else if (value == ZMQ_PROTOCOL_ERROR_ZMTP_MECHANISM_MISMATCH) {
      why = "the peer does not use CURVE: a worker without --curve-secret?";
    } else if (value == ZMQ_PROTOCOL_ERROR_ZMTP_CRYPTOGRAPHIC) {
      why =
          "the CURVE handshake does not decrypt: does the worker trust this coordinator's "
          "public key (--server-key)?";
    } else {
      char code[16];
      std::snprintf(code, sizeof(code), "0x%08x", value);
      why = std::string("protocol error ") + code;
    }
    VABS_LOG(Warning) << "refused a connection on " << endpoint << ": " << why << " [" << n
                      << " handshake failures so far]";
  }
}

Result<std::unique_ptr<CurveServerAuth>> CurveServerAuth::Start(
    zmq::context_t& context, zmq::socket_t& socket, const std::string& secret_path,
    const std::string& allow_list_path) {
  VABS_ASSIGN_OR_RETURN(KeyPair keys, LoadKeyPairFromSecret(secret_path));
  VABS_ASSIGN_OR_RETURN(AllowList allowed, LoadAllowList(allow_list_path));
  if (allowed.size() == 0) {
    VABS_LOG(Warning) << "allow-list " << allow_list_path
                      << " is empty: no worker will be admitted until keys are added";
  }
  std::unique_ptr<CurveServerAuth> auth(new CurveServerAuth());
  auth->public_key_ = keys.public_key;
  auth->allow_list_path_ = allow_list_path;
  VABS_ASSIGN_OR_RETURN(auth->zap_, ZapHandler::Start(context, std::move(allowed)));
  VABS_ASSIGN_OR_RETURN(auth->monitor_, HandshakeMonitor::Start(context, socket));
  VABS_RETURN_IF_ERROR(ConfigureCurveServer(socket, keys));
  VABS_LOG(Info) << "CURVE on: server key " << keys.public_key << ", "
                 << auth->zap_->allowed_count() << " worker keys allowed (" << allow_list_path
                 << ")";
  return auth;
}

Status CurveServerAuth::ReloadAllowList() {
  VABS_ASSIGN_OR_RETURN(AllowList allowed, LoadAllowList(allow_list_path_));
  VABS_LOG(Info) << "reloaded " << allow_list_path_ << ": " << allowed.size()
                 << " worker keys allowed";
  zap_->SetAllowList(std::move(allowed));
  return Status::Ok();
}

int RunKeygen(int argc, char** argv) {
  CLI::App app(
      "Write a CURVE key pair: DIR/NAME.pub and DIR/NAME.secret (mode 0600).\n"
      "The coordinator uses its pair as the server; each worker key's .pub line goes "
      "on the coordinator's allow-list.",
      "vabs keygen");
  std::string out_dir;
  std::string name = "vabs";
  std::string allow_list;
  bool force = false;
  bool json = false;
  app.add_option("--out", out_dir, "directory for the key files (created 0700)")->required();
  app.add_option("--name", name, "file name stem, e.g. coordinator or worker-0")
      ->capture_default_str();
  app.add_option("--allow-list", allow_list,
                 "also append the public key to this allow-list file (created if missing)");
  app.add_flag("--force", force, "replace existing key files of that name");
  app.add_flag("--json", json, "print one JSON object instead of text");
  if (int rc = ParseCommandLine(app, argc, argv); rc >= 0) return rc;
  auto keys = GenerateKeyPair();
  Status status = keys.status();
  if (keys.ok()) status = WriteKeyPair(out_dir, name, *keys, force);
  if (status.ok() && !allow_list.empty()) {
    status = AppendToAllowList(allow_list, keys->public_key, name);
  }
  if (!status.ok()) {
    std::fprintf(stderr, "vabs keygen: %s\n", status.ToString().c_str());
    return status.code() == StatusCode::kInvalidArgument ||
                   status.code() == StatusCode::kAlreadyExists
               ? 2
               : 1;
  }
  const std::string pub = PublicKeyPath(out_dir, name);
  const std::string sec = SecretKeyPath(out_dir, name);
  if (json) {
    nlohmann::json j = {{"name", name},
                        {"public_key", keys->public_key},
                        {"public_file", pub},
                        {"secret_file", sec}};
    if (!allow_list.empty()) j["allow_list"] = allow_list;
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("public key %s\nwrote %s\nwrote %s (keep it private)\n", keys->public_key.c_str(),
                pub.c_str(), sec.c_str());
    if (!allow_list.empty()) std::printf("allowed in %s\n", allow_list.c_str());
  }
  return 0;
}

}  // namespace vabs::coordinator
