// CURVE key files and allow-lists: parsing, validation, atomic writing with safe modes. The
// Z85 text of a key is libzmq's codec (zmq_z85_encode / zmq_z85_decode).
#include "shared/curve_keys.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include <zmq.h>

#include "shared/log.h"
#include "shared/textproto.h"

namespace vabs {
namespace {

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const size_t e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

// Splits a trimmed line into its first whitespace-delimited token and the trimmed rest.
void SplitFirstToken(const std::string& line, std::string* token, std::string* rest) {
  const size_t end = line.find_first_of(" \t");
  *token = line.substr(0, end);
  *rest = end == std::string::npos ? "" : Trim(line.substr(end));
}

bool IsValidName(const std::string& name) {
  if (name.empty() || name == "." || name == "..") return false;
  for (char c : name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-')) {
      return false;
    }
  }
  return true;
}

// Writes `contents` to `path` through a temp file created with `mode`, fsync, rename, so a
// reader never sees half a key and a secret is never briefly world-readable.
Status WriteFileWithMode(const std::string& path, const std::string& contents, mode_t mode) {
  const std::string tmp = path + ".tmp." + std::to_string(getpid());
  const int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
  if (fd < 0) {
    return Status::Unavailable("cannot create " + tmp + ": " + std::strerror(errno) +
                               "; check that the directory exists and is writable");
  }
  // open() applies the umask; set the exact mode we promise.
  bool ok = fchmod(fd, mode) == 0;
  size_t written = 0;
  while (ok && written < contents.size()) {
    const ssize_t n = write(fd, contents.data() + written, contents.size() - written);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) written += static_cast<size_t>(n);
  }
  ok = ok && fsync(fd) == 0;
  const int saved_errno = errno;
  close(fd);
  if (!ok || rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = ok ? errno : saved_errno;
    unlink(tmp.c_str());
    return Status::Unavailable("cannot write " + path + ": " + std::strerror(e));
  }
  return Status::Ok();
}

bool FileExists(const std::string& path) {
  struct stat st;
  return stat(path.c_str(), &st) == 0;
}

}  // namespace

bool IsValidZ85Key(const std::string& key) { return DecodeZ85Key(key).ok(); }

Result<std::string> DecodeZ85Key(const std::string& key) {
  if (key.size() != kCurveKeyZ85Length) {
    return Status::InvalidArgument("a CURVE key is 40 Z85 characters, got " +
                                   std::to_string(key.size()));
  }
  // zmq_z85_decode reads a C string: a NUL inside the key would end it early.
  const size_t nul = key.find('\0');
  if (nul != std::string::npos) {
    return Status::InvalidArgument("character " + std::to_string(nul + 1) +
                                   " of the key is not in the Z85 alphabet");
  }
  uint8_t raw[32];
  if (zmq_z85_decode(raw, key.c_str()) == nullptr) {
    return Status::InvalidArgument(
        "the key is not Z85: a character outside the Z85 alphabet, or a group of 5 characters "
        "above 2^32 - 1");
  }
  return std::string(reinterpret_cast<const char*>(raw), sizeof(raw));
}

Result<std::string> EncodeZ85Key(const std::string& raw) {
  if (raw.size() != 32) {
    return Status::InvalidArgument("a CURVE key is 32 bytes, got " + std::to_string(raw.size()));
  }
  char out[kCurveKeyZ85Length + 1];
  const bool ok = zmq_z85_encode(out, reinterpret_cast<const uint8_t*>(raw.data()), raw.size());
  VABS_CHECK(ok);  // 32 bytes is a multiple of 4: libzmq encodes it
  return std::string(out, kCurveKeyZ85Length);
}

Result<std::string> ParseKeyFile(const std::string& text, const std::string& header,
                                 const std::string& source_name) {
  const bool want_public = header == kCurvePublicKeyHeader;
  const char* kind = want_public ? "public" : "secret";
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line) || Trim(line) != header) {
    const std::string first = Trim(line);
    if (first == kCurveSecretKeyHeader || first == kCurvePublicKeyHeader) {
      return Status::Corruption(
          source_name + ":1: this is a " + std::string(want_public ? "secret" : "public") +
          " key file, expected the " + kind + " one (vabs keygen writes NAME.pub and NAME.secret)");
    }
    return Status::Corruption(source_name + ":1: missing the header line \"" + header +
                              "\"; write key files with `vabs keygen`");
  }
  std::string key;
  int line_no = 1;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string t = Trim(line);
    if (t.empty()) continue;
    std::string token, rest;
    SplitFirstToken(t, &token, &rest);
    const bool is_key = token.size() == kCurveKeyZ85Length && IsValidZ85Key(token);
    if (!is_key && t[0] == '#') continue;
    const std::string where = source_name + ":" + std::to_string(line_no) + ": ";
    if (!is_key) {
      const Status why = DecodeZ85Key(token).status();
      return Status::Corruption(where + "not a Z85 " + std::string(kind) + " key (" +
                                (why.ok() ? "trailing text" : why.message()) + ")");
    }
    if (!rest.empty() && rest[0] != '#') {
      return Status::Corruption(where + "unexpected text after the key; comments start with #");
    }
    if (!key.empty()) {
      return Status::Corruption(where + "a second key; a key file holds exactly one");
    }
    key = token;
  }
  if (key.empty()) {
    return Status::Corruption(source_name + ": no key after the header line");
  }
  return key;
}

Result<std::string> LoadPublicKey(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) {
    return Status::NotFound("cannot read public key file " + path +
                            "; create one with `vabs keygen --out DIR --name NAME`");
  }
  return ParseKeyFile(*text, kCurvePublicKeyHeader, path);
}

Result<std::string> LoadSecretKey(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) {
    return Status::NotFound("cannot read secret key file " + path +
                            "; create one with `vabs keygen --out DIR --name NAME`");
  }
  // The kind first: a .pub given by mistake is the wrong file, not one to chmod.
  VABS_ASSIGN_OR_RETURN(std::string key, ParseKeyFile(*text, kCurveSecretKeyHeader, path));
  struct stat st;
  if (stat(path.c_str(), &st) == 0 && (st.st_mode & 077) != 0) {
    VABS_LOG(Warning) << "secret key file " << path << " is readable by group or others (mode "
                      << std::oct << (st.st_mode & 0777) << "); run chmod 600 " << path;
  }
  return key;
}

std::string PublicKeyPath(const std::string& dir, const std::string& name) {
  return dir + "/" + name + ".pub";
}
std::string SecretKeyPath(const std::string& dir, const std::string& name) {
  return dir + "/" + name + ".secret";
}

Result<KeyPair> LoadKeyPair(const std::string& dir, const std::string& name) {
  KeyPair keys;
  VABS_ASSIGN_OR_RETURN(keys.public_key, LoadPublicKey(PublicKeyPath(dir, name)));
  VABS_ASSIGN_OR_RETURN(keys.secret_key, LoadSecretKey(SecretKeyPath(dir, name)));
  return keys;
}

Status WriteKeyPair(const std::string& dir, const std::string& name, const KeyPair& keys,
                    bool overwrite) {
  if (!IsValidName(name)) {
    return Status::InvalidArgument("key name \"" + name +
                                   "\" must be letters, digits, '_', '.' or '-'");
  }
  if (!IsValidZ85Key(keys.public_key) || !IsValidZ85Key(keys.secret_key)) {
    return Status::InvalidArgument("key pair \"" + name + "\" is not two 40-character Z85 keys");
  }
  if (mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) {
    return Status::Unavailable("cannot create key directory " + dir + ": " + std::strerror(errno));
  }
  const std::string pub = PublicKeyPath(dir, name);
  const std::string sec = SecretKeyPath(dir, name);
  if (!overwrite && (FileExists(pub) || FileExists(sec))) {
    return Status::AlreadyExists("key files for \"" + name + "\" already exist in " + dir +
                                 "; pick another --name or pass --force to replace them");
  }
  // Secret first: a public file never exists without its secret.
  VABS_RETURN_IF_ERROR(WriteFileWithMode(
      sec, std::string(kCurveSecretKeyHeader) + "\n" + keys.secret_key + "\n", 0600));
  return WriteFileWithMode(
      pub, std::string(kCurvePublicKeyHeader) + "\n" + keys.public_key + "  # " + name + "\n",
      0644);
}

Result<AllowList> ParseAllowList(const std::string& text, const std::string& source_name) {
  AllowList list;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string t = Trim(line);
    if (t.empty()) continue;
    std::string token, rest;
    SplitFirstToken(t, &token, &rest);
    // '#' is a Z85 digit but too large to start a group: a '#' line is never a key.
    const bool is_key = token.size() == kCurveKeyZ85Length && IsValidZ85Key(token);
    if (!is_key && t[0] == '#') continue;
    const std::string where = source_name + ":" + std::to_string(line_no) + ": ";
    if (!is_key) {
      const Status why = DecodeZ85Key(token).status();
      return Status::Corruption(where + "not a Z85 public key (" +
                                (why.ok() ? "trailing text" : why.message()) +
                                "); the allow-list holds one key per line, # for comments");
    }
    if (!rest.empty() && rest[0] != '#') {
      return Status::Corruption(where + "unexpected text after the key; comments start with #");
    }
    list.names_by_key[token] = rest.empty() ? "" : Trim(rest.substr(1));
  }
  return list;
}

Result<AllowList> LoadAllowList(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) {
    return Status::NotFound("cannot read allow-list " + path +
                            "; list worker public keys there, one per line "
                            "(cat keys/worker*.pub > " +
                            path + ")");
  }
  return ParseAllowList(*text, path);
}

Status AppendToAllowList(const std::string& path, const std::string& public_key,
                         const std::string& name) {
  if (!IsValidZ85Key(public_key)) {
    return Status::InvalidArgument("not a Z85 public key: \"" + public_key + "\"");
  }
  std::string contents;
  if (FileExists(path)) {
    VABS_ASSIGN_OR_RETURN(contents, ReadFile(path));
    VABS_ASSIGN_OR_RETURN(AllowList existing, ParseAllowList(contents, path));
    if (existing.Contains(public_key)) return Status::Ok();
    if (!contents.empty() && contents.back() != '\n') contents += "\n";
  } else {
    contents = "# vabs allow-list: worker public keys (Z85), one per line; # starts a comment\n";
  }
  contents += public_key + "  # " + name + "\n";
  return WriteFileWithMode(path, contents, 0644);
}

}  // namespace vabs
