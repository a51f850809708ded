// `vabs bench train` and `vabs bench eval`: the learning jobs' real code paths, timed on a
// small dataset built by the real collect, train_perception and abstract jobs in a temporary
// store.
#pragma once

namespace vabs::bench {

// Training samples/s of the TRAIN_POLICY job against the same CILRS model and loop as a
// PyTorch script (bench/train_cilrs.py, Debian's /usr/bin/python3), same data, batch and
// threads, side by side; one JSON line per thread count. Returns the process exit code.
int RunBenchTrain(int argc, char** argv);

// Closed-loop evaluation episodes/s, batched (every episode in lockstep) against one episode
// at a time, same policy, routes and seeds; checks that the outcomes are identical. For a
// Standard or Hybrid policy (--variant std|hybrid, or such a --model) also the perception's
// CPU time per image and its share of a step. One JSON line. Returns the process exit code.
int RunBenchEval(int argc, char** argv);

}  // namespace vabs::bench
