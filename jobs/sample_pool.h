// The samples a training job holds in memory: as many shards of a dataset as fit a byte
// budget, split by a predicate (training vs held-out validation). A dataset larger than the
// budget streams: Rotate() drops the oldest resident shard and reads the next one, so over a
// long training every shard is visited and memory stays bounded. Internal to jobs/; no torch.
#pragma once

#include <deque>
#include <functional>
#include <utility>
#include <vector>

#include "jobs/dataset/shard.h"

namespace vabs::jobs {

class SamplePool {
 public:
  using Predicate = std::function<bool(const Sample&)>;

  // Reads shards (in an order shuffled by `seed`) until `max_bytes` of samples are resident.
  // Returns {samples where keep() is true, the others}; the second pool never rotates.
  // Corruption (with the shard's path) from the reader.
  static Result<std::pair<SamplePool, SamplePool>> Load(const DatasetReader& reader,
                                                        int64_t max_bytes, uint64_t seed,
                                                        const Predicate& keep);

  int64_t size() const { return static_cast<int64_t>(index_.size()); }
  const Sample& at(int64_t i) const {
    const auto [shard, pos] = index_[static_cast<size_t>(i)];
    return shards_[shard].second[pos];
  }
  // True when every shard of the dataset is resident (Rotate is then a no-op).
  bool complete() const { return complete_; }
  Status Rotate();

 private:
  void Reindex();
  const DatasetReader* reader_ = nullptr;
  Predicate keep_;
  std::vector<int> order_;  // shard read order
  size_t next_ = 0;         // next position in order_ to read
  bool complete_ = true;
  std::deque<std::pair<int, std::vector<Sample>>> shards_;  // resident: shard id, kept samples
  std::vector<std::pair<int, int>> index_;                  // flat → (resident slot, position)
};

}  // namespace vabs::jobs
