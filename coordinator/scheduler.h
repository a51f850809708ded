// Which ready job goes out next: the one with the longest remaining path to a sink
// of the DAG, by estimated cost, so that long chains (collect -> train -> evaluate) start
// early and short independent jobs fill the cores around them. Ties keep queue order.
#pragma once

#include <algorithm>
#include <cstdint>
#include <queue>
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
  // Priorities by job index (a job past the end has priority 0). Re-ranks the queued jobs.
  void SetPriorities(std::vector<double> priorities) {
    priorities_ = std::move(priorities);
    std::vector<Entry> entries;
    while (!heap_.empty()) {
      entries.push_back(heap_.top());
      heap_.pop();
    }
    for (Entry& e : entries) {
      e.priority = PriorityOf(e.job);
      heap_.push(e);
    }
  }
  const std::vector<double>& priorities() const { return priorities_; }

  void push_back(uint32_t job) { heap_.push({PriorityOf(job), next_back_++, job}); }
  void push_front(uint32_t job) { heap_.push({PriorityOf(job), next_front_--, job}); }
  uint32_t front() const { return heap_.top().job; }
  void pop_front() { heap_.pop(); }
  bool empty() const { return heap_.empty(); }
  size_t size() const { return heap_.size(); }

 private:
  struct Entry {
    double priority;
    int64_t order;  // smaller goes first among equal priorities
    uint32_t job;
    bool operator<(const Entry& other) const {  // "lower rank" for std::priority_queue
      if (priority != other.priority) return priority < other.priority;
      return order > other.order;
    }
  };
  double PriorityOf(uint32_t job) const {
    return job < priorities_.size() ? priorities_[job] : 0.0;
  }

  std::vector<double> priorities_;
  std::priority_queue<Entry> heap_;
  int64_t next_back_ = 0, next_front_ = -1;
};

}  // namespace vabs::coordinator
