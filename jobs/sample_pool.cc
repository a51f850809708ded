#include "jobs/sample_pool.h"

#include <algorithm>

#include "shared/rng.h"

namespace vabs::jobs {
namespace {

int64_t SampleBytes(const Sample& s) {
  return static_cast<int64_t>(s.rgb.size() + s.labels.size() + s.boxes.size() * sizeof(SampleBox) +
                              sizeof(Sample));
}

}  // namespace

Result<std::pair<SamplePool, SamplePool>> SamplePool::Load(const DatasetReader& reader,
                                                           int64_t max_bytes, uint64_t seed,
                                                           const Predicate& keep) {
  SamplePool train, held;
  train.reader_ = &reader;
  train.keep_ = keep;
  train.order_.resize(reader.num_shards());
  for (int i = 0; i < reader.num_shards(); ++i) train.order_[i] = i;
  Rng rng(seed);
  for (int i = reader.num_shards() - 1; i > 0; --i) {
    std::swap(train.order_[i], train.order_[rng.Below(static_cast<uint64_t>(i) + 1)]);
  }
  int64_t bytes = 0;
  std::vector<Sample> held_samples;
  while (train.next_ < train.order_.size() && bytes < max_bytes) {
    const int shard = train.order_[train.next_++];
    VABS_ASSIGN_OR_RETURN(auto samples, reader.ReadShard(shard));
    std::vector<Sample> kept;
    for (auto& s : samples) {
      bytes += SampleBytes(s);
      (keep(s) ? kept : held_samples).push_back(std::move(s));
    }
    train.shards_.emplace_back(shard, std::move(kept));
  }
  train.complete_ = train.next_ == train.order_.size();
  if (!train.complete_) train.next_ %= train.order_.size();
  train.Reindex();
  held.shards_.emplace_back(-1, std::move(held_samples));
  held.Reindex();
  return std::make_pair(std::move(train), std::move(held));
}

Status SamplePool::Rotate() {
  if (complete_ || reader_ == nullptr) return Status::Ok();
  const int shard = order_[next_];
  next_ = (next_ + 1) % order_.size();
  VABS_ASSIGN_OR_RETURN(auto samples, reader_->ReadShard(shard));
  std::vector<Sample> kept;
  for (auto& s : samples) {
    if (keep_(s)) kept.push_back(std::move(s));
  }
  shards_.pop_front();
  shards_.emplace_back(shard, std::move(kept));
  Reindex();
  return Status::Ok();
}

void SamplePool::Reindex() {
  index_.clear();
  for (size_t slot = 0; slot < shards_.size(); ++slot) {
    for (size_t i = 0; i < shards_[slot].second.size(); ++i) {
      index_.emplace_back(static_cast<int>(slot), static_cast<int>(i));
    }
  }
}

}  // namespace vabs::jobs
