// Which ready job goes out next: the one with the longest remaining path to a sink
// of the DAG, by estimated cost, so that long chains (collect -> train -> evaluate) start
// early and short independent jobs fill the cores around them. Ties keep queue order.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

namespace vabs::coordinator {

// remaining[i] = cost[i] + max over dependents d of remaining[d]; `dependents` lists, for
// each job, the jobs that read its output. Jobs must be in topological order (inputs before
// dependents), as plans are: dependents[i] holds indices > i.
template <typename DependentsOf>
std::vector<double> RemainingPathSeconds(const std::vector<double>& cost,
                                         const DependentsOf& dependents) {
  std::vector<double> remaining(cost.size(), 0.0);
  for (size_t i = cost.size(); i-- > 0;) {
    double longest = 0.0;
    for (uint32_t d : dependents(i)) longest = std::max(longest, remaining[d]);
    remaining[i] = cost[i] + longest;
  }
  return remaining;
}

// The ready jobs, highest priority first; among equal priorities, first in first out, and a
// requeued job (push_front) ahead of the others. Shaped like the deque it replaces.
class ReadyQueue {
 public:
  // Priorities by job index (a job past the end has priority 0). Re-ranks the queued jobs in
  // O(n) (one make_heap), which matters at 100,000 queued jobs re-ranked 17 times.
  void SetPriorities(std::vector<double> priorities) {
    priorities_ = std::move(priorities);
    for (Entry& e : heap_) e.priority = PriorityOf(e.job);
    std::make_heap(heap_.begin(), heap_.end());
  }
  const std::vector<double>& priorities() const { return priorities_; }

  void push_back(uint32_t job) { Push({PriorityOf(job), next_back_++, job}); }
  void push_front(uint32_t job) { Push({PriorityOf(job), next_front_--, job}); }
  uint32_t front() const { return heap_.front().job; }
  void pop_front() {
    std::pop_heap(heap_.begin(), heap_.end());
    heap_.pop_back();
  }
  bool empty() const { return heap_.empty(); }
  size_t size() const { return heap_.size(); }

 private:
  struct Entry {
    double priority;
    int64_t order;  // smaller goes first among equal priorities
    uint32_t job;
    bool operator<(const Entry& other) const {  // "lower rank", for a max-heap
      if (priority != other.priority) return priority < other.priority;
      return order > other.order;
    }
  };
  void Push(Entry e) {
    heap_.push_back(e);
    std::push_heap(heap_.begin(), heap_.end());
  }
  double PriorityOf(uint32_t job) const {
    return job < priorities_.size() ? priorities_[job] : 0.0;
  }

  std::vector<double> priorities_;
  std::vector<Entry> heap_;  // a max-heap by operator<
  int64_t next_back_ = 0, next_front_ = -1;
};

}  // namespace vabs::coordinator
