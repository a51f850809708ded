// CURVE key files and the coordinator's allow-list of worker keys (docs/cluster.md).
// File formats only: no sockets here (shared/curve_client.h generates keys and uses them); the
// Z85 codec is libzmq's, so this is part of vabs_transport.
//
// A key is 32 bytes written as Z85 text (40 characters, ZeroMQ's zmq_z85_encode). Each key
// lives in its own small text file whose first line is a header naming what it holds:
//
//   <name>.pub       # vabs-curve-public-key v1
//                    <40 Z85 characters>
//   <name>.secret    # vabs-curve-secret-key v1        (file mode 0600)
//                    <40 Z85 characters>
//
// Further lines that are blank or start with '#' are ignored. Because the public header is a
// comment line, concatenating public key files gives a valid allow-list:
//
//   # allowed worker keys: one Z85 key per line, '#' starts a comment
//   rq:rM>}U?@Lns47E1%kR.o@n%FcmmsL/@{H8]yf7   # worker-0
#pragma once

#include <map>
#include <string>

#include "shared/status.h"

namespace vabs {

inline constexpr char kCurvePublicKeyHeader[] = "# vabs-curve-public-key v1";
inline constexpr char kCurveSecretKeyHeader[] = "# vabs-curve-secret-key v1";
inline constexpr size_t kCurveKeyZ85Length = 40;

// A CURVE key pair, both halves in Z85 text. The secret may be empty where only the public
// half is known (a peer's key).
struct KeyPair {
  std::string public_key;
  std::string secret_key;
};

// The worker public keys a coordinator accepts: Z85 key -> the comment on its line (often the
// worker's name; empty when there is none).
struct AllowList {
  std::map<std::string, std::string> names_by_key;

  bool Contains(const std::string& public_key_z85) const {
    return names_by_key.count(public_key_z85) != 0;
  }
  size_t size() const { return names_by_key.size(); }
};

// True if `key` is 40 characters of the Z85 alphabet that decode to 32 bytes.
bool IsValidZ85Key(const std::string& key);

// Decodes a valid Z85 key into 32 raw bytes; InvalidArgument if IsValidZ85Key(key) is false.
Result<std::string> DecodeZ85Key(const std::string& key);
// Encodes 32 raw bytes as Z85 text; InvalidArgument if `raw` is not 32 bytes.
Result<std::string> EncodeZ85Key(const std::string& raw);

// Parses the text of a key file. `header` is kCurvePublicKeyHeader or kCurveSecretKeyHeader;
// `source_name` names the file in errors. Corruption on a missing or wrong header (a secret
// file read as a public one says so), a malformed key, or more than one key.
Result<std::string> ParseKeyFile(const std::string& text, const std::string& header,
                                 const std::string& source_name);

// Reads a public / secret key file. NotFound (naming the path) if it cannot be read;
// Corruption as ParseKeyFile. LoadSecretKey logs a warning when the file is readable by group
// or others.
Result<std::string> LoadPublicKey(const std::string& path);
Result<std::string> LoadSecretKey(const std::string& path);

// Loads `<dir>/<name>.pub` and `<dir>/<name>.secret`.
Result<KeyPair> LoadKeyPair(const std::string& dir, const std::string& name);

// Writes `<dir>/<name>.pub` (0644) and `<dir>/<name>.secret` (0600), each atomically, creating
// `dir` (0700) if needed. AlreadyExists if either file exists and `overwrite` is false;
// InvalidArgument if a key is malformed or `name` is not [A-Za-z0-9_.-]+.
Status WriteKeyPair(const std::string& dir, const std::string& name, const KeyPair& keys,
                    bool overwrite);

// The two file paths WriteKeyPair writes.
std::string PublicKeyPath(const std::string& dir, const std::string& name);
std::string SecretKeyPath(const std::string& dir, const std::string& name);

// Parses an allow-list: one Z85 key per line, optionally followed by a '#' comment that names
// it; blank lines and lines starting with '#' are ignored. Corruption "<source>:<line>: ..."
// on a line that is not a valid key. An empty list is valid (it allows nobody).
Result<AllowList> ParseAllowList(const std::string& text, const std::string& source_name);
// Reads and parses an allow-list file; NotFound (naming the path) if it cannot be read.
Result<AllowList> LoadAllowList(const std::string& path);

// Appends "<key>  # <name>" to an allow-list file, creating it if missing. A key already on
// the list is not added twice.
Status AppendToAllowList(const std::string& path, const std::string& public_key,
                         const std::string& name);

}  // namespace vabs
