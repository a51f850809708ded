#include "jobs/models/checkpoint.h"

#include <cstring>
#include <filesystem>
#include <fstream>

#include "shared/hash.h"

namespace vabs::jobs {
namespace {

template <typename T>
void Put(std::string* out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}

std::array<uint8_t, 32> Digest(const CheckpointFile& f) {
  Sha256 h;
  h.UpdateU64(f.kind.size());
  h.Update(f.kind);
  h.UpdateU64(f.config_json.size());
  h.Update(f.config_json);
  h.Update(f.payload);
  return h.Digest();
}

}  // namespace

std::string EncodeCheckpoint(const CheckpointFile& f) {
  std::string out(kCheckpointMagic, sizeof(kCheckpointMagic));
  Put(&out, kCheckpointVersion);
  Put(&out, static_cast<uint16_t>(f.kind.size()));
  out += f.kind;
  Put(&out, static_cast<uint32_t>(f.config_json.size()));
  out += f.config_json;
  Put(&out, static_cast<uint64_t>(f.payload.size()));
  const auto d = Digest(f);
  out.append(reinterpret_cast<const char*>(d.data()), d.size());
  out += f.payload;
  return out;
}

Result<CheckpointFile> DecodeCheckpoint(const std::string& bytes, const std::string& source,
                                        const std::string& expected_kind) {
  auto bad = [&](const std::string& what) {
    return Status::Corruption(source + ": " + what +
                              " (a damaged or truncated model file; retrain it by deleting its "
                              "store folder)");
  };
  size_t pos = 0;
  auto take = [&](void* dst, size_t n) {
    if (bytes.size() - pos < n) return false;
    std::memcpy(dst, bytes.data() + pos, n);
    pos += n;
    return true;
  };
  char magic[8];
  if (!take(magic, 8) || std::memcmp(magic, kCheckpointMagic, 8) != 0) {
    return bad("not a vabs model file (bad magic)");
  }
  uint32_t version = 0;
  if (!take(&version, 4)) return bad("truncated header");
  if (version != kCheckpointVersion) {
    return bad("model file version " + std::to_string(version) + ", this build reads " +
               std::to_string(kCheckpointVersion));
  }
  CheckpointFile f;
  uint16_t kind_len = 0;
  uint32_t config_len = 0;
  uint64_t payload_len = 0;
  if (!take(&kind_len, 2)) return bad("truncated header");
  f.kind.resize(kind_len);
  if (!take(f.kind.data(), kind_len) || !take(&config_len, 4)) return bad("truncated header");
  if (config_len > bytes.size() - pos) return bad("truncated config");
  f.config_json.resize(config_len);
  if (!take(f.config_json.data(), config_len) || !take(&payload_len, 8)) {
    return bad("truncated header");
  }
  std::array<uint8_t, 32> digest;
  if (!take(digest.data(), 32)) return bad("truncated header");
  if (payload_len != bytes.size() - pos) {
    return bad("payload is " + std::to_string(bytes.size() - pos) + " bytes, the header says " +
               std::to_string(payload_len));
  }
  f.payload = bytes.substr(pos);
  if (Digest(f) != digest) return bad("checksum mismatch");
  if (!expected_kind.empty() && f.kind != expected_kind) {
    return Status::Corruption(source + ": a \"" + f.kind + "\" model file where a \"" +
                              expected_kind + "\" one was expected");
  }
  return f;
}

Status WriteCheckpoint(const std::string& path, const CheckpointFile& file) {
  const std::string tmp = path + ".tmp";
  std::error_code ec;
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Status::Unavailable("cannot create " + tmp);
    const std::string bytes = EncodeCheckpoint(file);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      out.close();
      std::filesystem::remove(tmp, ec);  // a partial file would only hold the disk
      return Status::Unavailable("cannot write " + path + " (" + std::to_string(bytes.size()) +
                                 " bytes): the disk is full or failing; free space on it");
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    const std::string why = ec.message();
    std::filesystem::remove(tmp, ec);
    return Status::Unavailable("cannot rename " + tmp + " to " + path + ": " + why);
  }
  return Status::Ok();
}

Result<CheckpointFile> ReadCheckpoint(const std::string& path, const std::string& expected_kind) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return Status::InvalidArgument(path + ": is a folder, not a model file; give the .ckpt file "
                                          "in it (perception.ckpt or policy.ckpt)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": model file not found");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return DecodeCheckpoint(bytes, path, expected_kind);
}

}  // namespace vabs::jobs
