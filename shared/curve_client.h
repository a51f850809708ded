// CURVE keys over libzmq and the client side of a CURVE socket (docs/cluster.md): what a
// worker needs to connect to a coordinator that requires CURVE. Shared, so the worker does not
// link the coordinator; the server side (ZAP handler, allow-list) is coordinator/curve_auth.h.
#pragma once

#include <string>
#include <zmq.hpp>

#include "shared/curve_keys.h"
#include "shared/status.h"

namespace vabs {

// A fresh key pair from libzmq's CSPRNG (zmq_curve_keypair). Unavailable if libzmq was built
// without CURVE support.
Result<KeyPair> GenerateKeyPair();

// The public key that belongs to a Z85 secret key (zmq_curve_public).
Result<std::string> DerivePublicKey(const std::string& secret_key);

// Loads a key pair from its secret key file alone (the public half is derived), which is all
// a worker or coordinator needs to be given: `--curve-secret keys/worker.secret`. NotFound /
// Corruption as LoadSecretKey.
Result<KeyPair> LoadKeyPairFromSecret(const std::string& secret_path);

// InvalidArgument unless both halves are valid Z85 and the public key matches the secret.
Status CheckKeyPair(const KeyPair& keys);

// Makes `socket` a CURVE client with its own `client` keys that trusts only a server whose
// public key is `server_public` (Z85). Call before connect.
Status ConfigureCurveClient(zmq::socket_t& socket, const KeyPair& client,
                            const std::string& server_public);

// A worker's CURVE setup from files (`vabs worker --curve-secret FILE --server-key FILE`): its
// key pair from the secret file, the coordinator's public key from its .pub file. Call before
// connect. NotFound / Corruption naming the file.
Status ConfigureCurveClientFromFiles(zmq::socket_t& socket, const std::string& secret_path,
                                     const std::string& server_public_path);

}  // namespace vabs
