// Artifact store: staging folders, manifests, atomic publication and verification.
#include "shared/artifact_store.h"

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <random>
#include <sstream>
#include <vector>

#include "shared/hash.h"
#include "shared/textproto.h"

namespace vabs {
namespace fs = std::filesystem;
namespace {

constexpr char kManifest[] = "MANIFEST";
constexpr char kResultFile[] = "result.pb";
constexpr char kManifestHeader[] = "vabs-manifest 1";

struct Entry {
  std::string sha256;
  uint64_t size = 0;
  std::string path;
};

Result<std::vector<Entry>> ParseManifest(const std::string& text, const std::string& where) {
  std::istringstream in(text);
  std::string line;
  if (!std::getline(in, line) || line != kManifestHeader) {
    return Status::Corruption(where + ": missing \"" + kManifestHeader + "\" header");
  }
  std::vector<Entry> entries;
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    std::istringstream fields(line);
    Entry e;
    if (!(fields >> e.sha256 >> e.size) || e.sha256.size() != 64) {
      return Status::Corruption(where + ":" + std::to_string(n) + ": malformed manifest line");
    }
    std::getline(fields >> std::ws, e.path);
    if (e.path.empty() || e.path.find("..") != std::string::npos || e.path[0] == '/') {
      return Status::Corruption(where + ":" + std::to_string(n) + ": bad path \"" + e.path + "\"");
    }
    entries.push_back(std::move(e));
  }
  return entries;
}

}  // namespace

Result<std::string> ArtifactStore::CreateStaging(const std::string& key) const {
  std::error_code ec;
  const fs::path base = fs::path(root_) / ".staging";
  fs::create_directories(base, ec);
  if (ec) {
    return Status::Unavailable(base.string() + ": cannot create the artifact store (" +
                               ec.message() + "); check --store and its permissions");
  }
  std::random_device rd;
  const std::string dir =
      (base / (key + "." + std::to_string(::getpid()) + "." + std::to_string(rd()))).string();
  fs::create_directory(dir, ec);
  if (ec) return Status::Unavailable(dir + ": cannot create staging folder (" + ec.message() + ")");
  return dir;
}

Status ArtifactStore::Commit(const std::string& staging, const std::string& key,
                             proto::JobResult* result) const {
  std::error_code ec;
  std::vector<std::string> files;
  for (auto it = fs::recursive_directory_iterator(staging, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (it->is_regular_file()) files.push_back(fs::relative(it->path(), staging).string());
  }
  if (ec) return Status::Unavailable(staging + ": cannot list job outputs (" + ec.message() + ")");
  std::sort(files.begin(), files.end());

  std::string manifest = std::string(kManifestHeader) + "\n";
  result->clear_artifacts();
  for (const auto& rel : files) {
    if (rel == kResultFile || rel == kManifest) continue;
    VABS_ASSIGN_OR_RETURN(std::string bytes, ReadFile(staging + "/" + rel));
    auto* a = result->add_artifacts();
    a->set_path(rel);
    a->set_sha256(Sha256Hex(bytes));
    a->set_size(bytes.size());
    manifest += a->sha256() + " " + std::to_string(a->size()) + " " + rel + "\n";
  }
  const std::string result_bytes = result->SerializeAsString();
  VABS_RETURN_IF_ERROR(WriteFileAtomic(staging + "/" + kResultFile, result_bytes));
  manifest += Sha256Hex(result_bytes) + " " + std::to_string(result_bytes.size()) + " " +
              kResultFile + "\n";
  VABS_RETURN_IF_ERROR(WriteFileAtomic(staging + "/" + kManifest, manifest));

  const std::string dest = KeyDir(key);
  if (::rename(staging.c_str(), dest.c_str()) == 0) return Status::Ok();
  // Someone published this key first: keep theirs if it verifies, else replace it.
  if (Load(key).ok()) {
    Discard(staging);
    return Status::Ok();
  }
  const std::string aside = dest + ".corrupt." + std::to_string(::getpid());
  fs::remove_all(aside, ec);
  if (::rename(dest.c_str(), aside.c_str()) != 0 || ::rename(staging.c_str(), dest.c_str()) != 0) {
    Discard(staging);
    return Status::Unavailable(dest + ": cannot publish the job's artifacts (rename failed)");
  }
  fs::remove_all(aside, ec);
  return Status::Ok();
}

void ArtifactStore::Discard(const std::string& staging) const {
  std::error_code ec;
  fs::remove_all(staging, ec);
}

Result<proto::JobResult> ArtifactStore::Load(const std::string& key) const {
  const std::string dir = KeyDir(key);
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Status::NotFound(dir + ": no stored result");
  auto text = ReadFile(dir + "/" + kManifest);
  if (!text.ok()) return Status::Corruption(dir + "/" + kManifest + ": missing manifest");
  VABS_ASSIGN_OR_RETURN(std::vector<Entry> entries, ParseManifest(*text, dir + "/" + kManifest));
  std::string result_bytes;
  bool has_result = false;
  for (const auto& e : entries) {
    auto bytes = ReadFile(dir + "/" + e.path);
    if (!bytes.ok())
      return Status::Corruption(dir + "/" + e.path + ": listed in the manifest but missing");
    if (bytes->size() != e.size || Sha256Hex(*bytes) != e.sha256) {
      return Status::Corruption(dir + "/" + e.path + ": sha256 differs from the manifest");
    }
    if (e.path == kResultFile) {
      result_bytes = std::move(bytes).value();
      has_result = true;
    }
  }
  if (!has_result) return Status::Corruption(dir + ": manifest lists no " + kResultFile);
  proto::JobResult result;
  if (!result.ParseFromString(result_bytes) || result.key() != key || !result.ok()) {
    return Status::Corruption(dir + "/" + kResultFile +
                              ": does not hold a successful result of this key");
  }
  return result;
}

}  // namespace vabs
