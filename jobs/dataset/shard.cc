// Shard layout (all integers little-endian):
//   magic "VABSSHRD" | u32 version | u32 width | u32 height | u8 has_rgb | u8 has_labels |
//   u16 labels_kind length | labels_kind bytes | u32 samples | u64 raw size |
//   u64 payload size | 32 bytes sha256(payload) | payload = zstd(samples, one after another)
// Sample: f32 speed | u8 command | f32 steer, throttle, brake | u8 camera | u8 weather |
//   u32 episode | u32 step | (version 2:) u8 reason, f32 lead_gap_m |
//   (version 3:) f32 target_speed_mps | [H*W*3 rgb] | [H*W labels] | u16 boxes |
//   boxes (u8 class, u16 x0 y0 x1 y1, f32 visible_fraction)
#include "jobs/dataset/shard.h"

#include <zstd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "shared/hash.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;

class Writer {
 public:
  explicit Writer(std::string* out) : out_(out) {}
  template <typename T>
  void Put(T v) {
    static_assert(std::is_trivially_copyable_v<T>);
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    out_->append(b, sizeof(T));
  }
  void Bytes(const void* p, size_t n) { out_->append(static_cast<const char*>(p), n); }

 private:
  std::string* out_;
};

class Reader {
 public:
  Reader(const char* p, size_t n) : p_(p), end_(p + n) {}
  template <typename T>
  bool Get(T* v) {
    if (static_cast<size_t>(end_ - p_) < sizeof(T)) return false;
    std::memcpy(v, p_, sizeof(T));
    p_ += sizeof(T);
    return true;
  }
  bool Bytes(void* dst, size_t n) {
    if (static_cast<size_t>(end_ - p_) < n) return false;
    std::memcpy(dst, p_, n);
    p_ += n;
    return true;
  }
  const char* pos() const { return p_; }
  size_t left() const { return static_cast<size_t>(end_ - p_); }

 private:
  const char* p_;
  const char* end_;
};

std::string EncodeSamples(const DatasetFormat& f, const std::vector<Sample>& samples) {
  std::string raw;
  const size_t px = static_cast<size_t>(f.width) * f.height;
  raw.reserve(samples.size() * (px * (f.has_rgb ? 4 : 1) + 64));
  Writer w(&raw);
  for (const auto& s : samples) {
    w.Put(s.speed_mps);
    w.Put(s.command);
    w.Put(s.steer);
    w.Put(s.throttle);
    w.Put(s.brake);
    w.Put(static_cast<uint8_t>(s.camera));
    w.Put(s.weather);
    w.Put(s.episode);
    w.Put(s.step);
    w.Put(s.reason);
    w.Put(s.lead_gap_m);
    w.Put(s.target_speed_mps);
    if (f.has_rgb) w.Bytes(s.rgb.data(), px * 3);
    if (f.has_labels) w.Bytes(s.labels.data(), px);
    w.Put(static_cast<uint16_t>(s.boxes.size()));
    for (const auto& b : s.boxes) {
      w.Put(b.class_id);
      w.Put(b.x0);
      w.Put(b.y0);
      w.Put(b.x1);
      w.Put(b.y1);
      w.Put(b.visible_fraction);
    }
  }
  return raw;
}

Status CheckSample(const DatasetFormat& f, const Sample& s) {
  const size_t px = static_cast<size_t>(f.width) * f.height;
  if (f.has_rgb && s.rgb.size() != px * 3) {
    return Status::InvalidArgument("sample rgb has " + std::to_string(s.rgb.size()) +
                                   " bytes, the dataset format wants " + std::to_string(px * 3));
  }
  if (f.has_labels && s.labels.size() != px) {
    return Status::InvalidArgument("sample labels have " + std::to_string(s.labels.size()) +
                                   " bytes, the dataset format wants " + std::to_string(px));
  }
  if (s.boxes.size() > 65535) return Status::InvalidArgument("sample has over 65535 boxes");
  return Status::Ok();
}

Result<std::string> ReadWhole(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot open " + path);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return Status::Unavailable("cannot read " + path);
  return bytes;
}

Status WriteAtomically(const std::string& path, const std::string& bytes) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Status::Unavailable("cannot create " + tmp + "; check that its folder exists and is writable");
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) return Status::Unavailable("cannot write " + tmp + " (disk full?)");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) return Status::Unavailable("cannot rename " + tmp + ": " + ec.message());
  return Status::Ok();
}

}  // namespace

std::string EncodeShard(const DatasetFormat& f, const std::vector<Sample>& samples,
                        int zstd_level) {
  const std::string raw = EncodeSamples(f, samples);
  std::string payload(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress(payload.data(), payload.size(), raw.data(), raw.size(), zstd_level);
  VABS_CHECK(!ZSTD_isError(n));
  payload.resize(n);
  const auto digest = [&] {
    Sha256 h;
    h.Update(payload);
    return h.Digest();
  }();
  std::string out;
  Writer w(&out);
  w.Bytes(kShardMagic, sizeof(kShardMagic));
  w.Put(kShardVersion);
  w.Put(static_cast<uint32_t>(f.width));
  w.Put(static_cast<uint32_t>(f.height));
  w.Put(static_cast<uint8_t>(f.has_rgb));
  w.Put(static_cast<uint8_t>(f.has_labels));
  w.Put(static_cast<uint16_t>(f.labels_kind.size()));
  w.Bytes(f.labels_kind.data(), f.labels_kind.size());
  w.Put(static_cast<uint32_t>(samples.size()));
  w.Put(static_cast<uint64_t>(raw.size()));
  w.Put(static_cast<uint64_t>(payload.size()));
  w.Bytes(digest.data(), digest.size());
  out += payload;
  return out;
}

Result<std::vector<Sample>> DecodeShard(const std::string& bytes, const std::string& source,
                                        DatasetFormat* format_out) {
  auto bad = [&](const std::string& what) {
    // <store>/<key>/<dataset>/<shard>: the folder of the job that wrote it.
    const std::string job_dir =
        std::filesystem::path(source).parent_path().parent_path().string();
    return Status::Corruption(source + ": " + what + " (a damaged or truncated dataset shard; "
                              "delete " + job_dir + ", the output of the job that wrote it, "
                              "then `vabs retry DB` runs that job and the jobs it failed "
                              "again)");
  };
  Reader r(bytes.data(), bytes.size());
  char magic[8];
  if (!r.Bytes(magic, 8) || std::memcmp(magic, kShardMagic, 8) != 0) {
    return bad("not a vabs dataset shard (bad magic)");
  }
  uint32_t version = 0, width = 0, height = 0, count = 0;
  uint8_t has_rgb = 0, has_labels = 0;
  uint16_t kind_len = 0;
  if (!r.Get(&version)) return bad("truncated header");
  if (version < kOldestShardVersion || version > kShardVersion) {
    return bad("shard version " + std::to_string(version) + ", this build reads versions " +
               std::to_string(kOldestShardVersion) + " to " + std::to_string(kShardVersion));
  }
  if (!r.Get(&width) || !r.Get(&height) || !r.Get(&has_rgb) || !r.Get(&has_labels) ||
      !r.Get(&kind_len)) {
    return bad("truncated header");
  }
  if (width == 0 || height == 0 || width > 4096 || height > 4096 || has_rgb > 1 ||
      has_labels > 1) {
    return bad("impossible header (" + std::to_string(width) + "x" + std::to_string(height) + ")");
  }
  std::string kind(kind_len, '\0');
  uint64_t raw_size = 0, payload_size = 0;
  uint8_t digest[32];
  if (!r.Bytes(kind.data(), kind_len) || !r.Get(&count) || !r.Get(&raw_size) ||
      !r.Get(&payload_size) || !r.Bytes(digest, 32)) {
    return bad("truncated header");
  }
  if (payload_size != r.left()) {
    return bad("payload is " + std::to_string(r.left()) + " bytes, the header says " +
               std::to_string(payload_size));
  }
  Sha256 h;
  h.Update(r.pos(), r.left());
  if (h.Digest() != std::to_array(digest)) return bad("checksum mismatch");
  const size_t px = static_cast<size_t>(width) * height;
  const size_t min_sample = 4 + 1 + 12 + 1 + 1 + 8 + 2 + px * (3 * has_rgb + has_labels);
  if (raw_size > (uint64_t{1} << 34) || count == 0 || raw_size < count * min_sample ||
      raw_size / count > min_sample + 65535 * 13) {
    return bad("impossible sizes in the header");
  }
  if (ZSTD_getFrameContentSize(r.pos(), r.left()) != raw_size) {
    return bad("compressed payload does not match the header");
  }
  std::string raw(raw_size, '\0');
  const size_t n = ZSTD_decompress(raw.data(), raw.size(), r.pos(), r.left());
  if (ZSTD_isError(n) || n != raw_size) return bad("payload does not decompress");

  DatasetFormat f;
  f.width = static_cast<int>(width);
  f.height = static_cast<int>(height);
  f.has_rgb = has_rgb;
  f.has_labels = has_labels;
  f.labels_kind = kind;
  std::vector<Sample> samples(count);
  Reader s(raw.data(), raw.size());
  for (auto& x : samples) {
    uint8_t camera = 0;
    uint16_t nboxes = 0;
    bool ok = s.Get(&x.speed_mps) && s.Get(&x.command) && s.Get(&x.steer) &&
              s.Get(&x.throttle) && s.Get(&x.brake) && s.Get(&camera) && s.Get(&x.weather) &&
              s.Get(&x.episode) && s.Get(&x.step) &&
              (version < 2 || (s.Get(&x.reason) && s.Get(&x.lead_gap_m))) &&
              (version < 3 || s.Get(&x.target_speed_mps));
    if (!ok || camera > 2) return bad("bad sample record");
    x.camera = static_cast<CameraSlot>(camera);
    if (f.has_rgb) {
      x.rgb.resize(px * 3);
      if (!s.Bytes(x.rgb.data(), px * 3)) return bad("truncated sample");
    }
    if (f.has_labels) {
      x.labels.resize(px);
      if (!s.Bytes(x.labels.data(), px)) return bad("truncated sample");
    }
    if (!s.Get(&nboxes)) return bad("truncated sample");
    x.boxes.resize(nboxes);
    for (auto& b : x.boxes) {
      if (!(s.Get(&b.class_id) && s.Get(&b.x0) && s.Get(&b.y0) && s.Get(&b.x1) && s.Get(&b.y1) &&
            s.Get(&b.visible_fraction))) {
        return bad("truncated box");
      }
    }
  }
  if (s.left() != 0) return bad("trailing bytes after the last sample");
  if (format_out != nullptr) *format_out = f;
  return samples;
}

DatasetWriter::DatasetWriter(std::string dir, DatasetFormat format, int samples_per_shard)
    : dir_(std::move(dir)), format_(std::move(format)), per_shard_(std::max(1, samples_per_shard)) {}

Status DatasetWriter::Add(Sample sample) {
  VABS_RETURN_IF_ERROR(CheckSample(format_, sample));
  pending_.push_back(std::move(sample));
  ++total_;
  if (static_cast<int>(pending_.size()) >= per_shard_) return Flush();
  return Status::Ok();
}

Status DatasetWriter::Flush() {
  if (pending_.empty()) return Status::Ok();
  std::error_code ec;
  fs::create_directories(dir_, ec);
  char name[32];
  std::snprintf(name, sizeof(name), "shard-%05zu.vds", shards_.size());
  const std::string bytes = EncodeShard(format_, pending_);
  VABS_RETURN_IF_ERROR(WriteAtomically(dir_ + "/" + name, bytes));
  bytes_ += static_cast<int64_t>(bytes.size());
  shards_.emplace_back(name, static_cast<int64_t>(pending_.size()));
  pending_.clear();
  return Status::Ok();
}

Status DatasetWriter::Finish() {
  VABS_RETURN_IF_ERROR(Flush());
  nlohmann::json index = {
      {"format", "vabs-dataset"},
      {"version", kShardVersion},
      {"width", format_.width},
      {"height", format_.height},
      {"has_rgb", format_.has_rgb},
      {"has_labels", format_.has_labels},
      {"labels_kind", format_.labels_kind},
      {"samples", total_},
  };
  auto& shards = index["shards"] = nlohmann::json::array();
  for (const auto& [file, n] : shards_) shards.push_back({{"file", file}, {"samples", n}});
  std::error_code ec;
  fs::create_directories(dir_, ec);
  return WriteAtomically(dir_ + "/index.json", index.dump(1));
}

Result<DatasetReader> DatasetReader::Open(const std::string& dir) {
  const std::string path = dir + "/index.json";
  auto text = ReadWhole(path);
  if (!text.ok()) return Status::NotFound(path + " not found: not a vabs dataset folder");
  DatasetReader r;
  r.dir_ = dir;
  try {
    const auto j = nlohmann::json::parse(*text);
    if (j.at("format") != "vabs-dataset") return Status::Corruption(path + ": not a vabs dataset index");
    if (const auto v = j.at("version").get<uint32_t>();
        v < kOldestShardVersion || v > kShardVersion) {
      return Status::Corruption(path + ": dataset version " + j.at("version").dump() +
                                ", this build reads versions " +
                                std::to_string(kOldestShardVersion) + " to " +
                                std::to_string(kShardVersion));
    }
    r.format_.width = j.at("width").get<int>();
    r.format_.height = j.at("height").get<int>();
    r.format_.has_rgb = j.at("has_rgb").get<bool>();
    r.format_.has_labels = j.at("has_labels").get<bool>();
    r.format_.labels_kind = j.at("labels_kind").get<std::string>();
    for (const auto& s : j.at("shards")) {
      const std::string file = s.at("file").get<std::string>();
      if (file.find('/') != std::string::npos || file.find("..") != std::string::npos) {
        return Status::Corruption(path + ": shard name \"" + file + "\" leaves the folder");
      }
      r.shards_.emplace_back(file, s.at("samples").get<int64_t>());
      r.total_ += r.shards_.back().second;
    }
  } catch (const std::exception& e) {
    return Status::Corruption(path + ": " + e.what());
  }
  return r;
}

Result<std::vector<Sample>> DatasetReader::ReadShard(int i) const {
  VABS_CHECK(i >= 0 && i < num_shards());
  const std::string path = dir_ + "/" + shards_[i].first;
  auto bytes = ReadWhole(path);
  if (!bytes.ok()) return Status::Corruption(path + ": missing shard of the dataset");
  DatasetFormat f;
  VABS_ASSIGN_OR_RETURN(auto samples, DecodeShard(*bytes, path, &f));
  if (static_cast<int64_t>(samples.size()) != shards_[i].second || f.width != format_.width ||
      f.height != format_.height || f.has_rgb != format_.has_rgb ||
      f.has_labels != format_.has_labels) {
    return Status::Corruption(path + ": shard does not match the dataset index");
  }
  return samples;
}

}  // namespace vabs::jobs
