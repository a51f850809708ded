// The compute threads of the jobs' models, for the tools outside jobs/ (benchmarks) that run
// the models' code paths directly. Torch-free: the definition is in jobs/models/torch_util.cc.
#pragma once

namespace vabs::jobs {

// Sets torch's intra-op threads for this process (what a job does with its `threads`).
void SetComputeThreads(int threads);

}  // namespace vabs::jobs
