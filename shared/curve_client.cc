// CURVE keys through libzmq and the client half of a CURVE socket. Raw zmq_* calls live in
// this adapter (and coordinator/curve_auth.cc for the server half).
#include "shared/curve_client.h"

namespace vabs {

Result<KeyPair> GenerateKeyPair() {
  if (!zmq_has("curve")) {
    return Status::Unavailable("this libzmq has no CURVE support; install Debian's libzmq5");
  }
  char public_key[41];
  char secret_key[41];
  if (zmq_curve_keypair(public_key, secret_key) != 0) {
    return Status::Internal(std::string("zmq_curve_keypair failed: ") + zmq_strerror(zmq_errno()));
  }
  return KeyPair{std::string(public_key, 40), std::string(secret_key, 40)};
}

Result<std::string> DerivePublicKey(const std::string& secret_key) {
  if (!IsValidZ85Key(secret_key)) {
    return Status::InvalidArgument("secret key is not 40 Z85 characters");
  }
  char public_key[41];
  if (zmq_curve_public(public_key, secret_key.c_str()) != 0) {
    return Status::Internal(std::string("zmq_curve_public failed: ") + zmq_strerror(zmq_errno()));
  }
  return std::string(public_key, 40);
}

Result<KeyPair> LoadKeyPairFromSecret(const std::string& secret_path) {
  KeyPair keys;
  VABS_ASSIGN_OR_RETURN(keys.secret_key, LoadSecretKey(secret_path));
  VABS_ASSIGN_OR_RETURN(keys.public_key, DerivePublicKey(keys.secret_key));
  return keys;
}

Status CheckKeyPair(const KeyPair& keys) {
  if (!IsValidZ85Key(keys.public_key)) {
    return Status::InvalidArgument("public key is not 40 Z85 characters");
  }
  VABS_ASSIGN_OR_RETURN(std::string derived, DerivePublicKey(keys.secret_key));
  if (derived != keys.public_key) {
    return Status::InvalidArgument(
        "the public key does not belong to the secret key; regenerate both with `vabs keygen`");
  }
  return Status::Ok();
}

Status ConfigureCurveClient(zmq::socket_t& socket, const KeyPair& client,
                            const std::string& server_public) {
  VABS_RETURN_IF_ERROR(CheckKeyPair(client).WithContext("worker CURVE keys"));
  if (!IsValidZ85Key(server_public)) {
    return Status::InvalidArgument(
        "the coordinator's public key is not 40 Z85 characters; pass its .pub file");
  }
  try {
    socket.set(zmq::sockopt::curve_serverkey, server_public);
    socket.set(zmq::sockopt::curve_publickey, client.public_key);
    socket.set(zmq::sockopt::curve_secretkey, client.secret_key);
  } catch (const zmq::error_t& e) {
    return Status::Internal(std::string("setting CURVE client options: ") + e.what());
  }
  return Status::Ok();
}

Status ConfigureCurveClientFromFiles(zmq::socket_t& socket, const std::string& secret_path,
                                     const std::string& server_public_path) {
  VABS_ASSIGN_OR_RETURN(KeyPair keys, LoadKeyPairFromSecret(secret_path));
  VABS_ASSIGN_OR_RETURN(std::string server_public, LoadPublicKey(server_public_path));
  return ConfigureCurveClient(socket, keys, server_public);
}

}  // namespace vabs
