// The content-addressed artifact store (docs/design.md): <root>/<key>/ holds a job's output files,
// its serialized JobResult (result.pb) and a MANIFEST with the sha256 of every file. A key's
// folder appears atomically (staging folder + rename), so a reader never sees half of it.
#pragma once

#include <string>

#include "shared/proto/job.pb.h"
#include "shared/status.h"

namespace vabs {

// Thread compatible; several processes may share one root (renames are atomic).
class ArtifactStore {
 public:
  explicit ArtifactStore(std::string root) : root_(std::move(root)) {}

  const std::string& root() const { return root_; }
  std::string KeyDir(const std::string& key) const { return root_ + "/" + key; }

  // Creates an empty staging folder for the outputs of `key` under <root>/.staging/.
  // Unavailable if the store cannot be written.
  Result<std::string> CreateStaging(const std::string& key) const;

  // Finishes a job's outputs: fills result->artifacts with the staged files, writes result.pb
  // and MANIFEST into `staging` and renames it to <root>/<key>. If a valid copy is already
  // there (another worker ran the same key), the staging folder is dropped; a corrupt one is
  // replaced. Unavailable on I/O errors.
  Status Commit(const std::string& staging, const std::string& key, proto::JobResult* result) const;

  // Removes a staging folder (a failed or cancelled job). Never fails.
  void Discard(const std::string& staging) const;

  // The stored result of `key`, after verifying every file against the manifest.
  // NotFound if the key has no folder; Corruption (naming the file) if the manifest is
  // malformed, a file is missing or its hash differs, or result.pb does not parse or names
  // another key.
  Result<proto::JobResult> Load(const std::string& key) const;

 private:
  std::string root_;
};

}  // namespace vabs
