// Small libtorch helpers shared by the training and inference jobs. Internal to jobs/.
#pragma once

#include <torch/torch.h>

#include <string>

#include "shared/status.h"

namespace vabs::jobs {

// Keeps freed tensor memory in the process (glibc's malloc thresholds) instead of mapping
// fresh pages every step; called by UseTorchThreads, once per process.
void KeepTensorMemoryInProcess();

// Sets torch's intra-op threads for this job (its OpenMP pool) and OpenBLAS's own pool to one
// thread (openblas_set_num_threads at run time: OPENBLAS_NUM_THREADS is read before main),
// after KeepTensorMemoryInProcess.
void UseTorchThreads(int threads);

// Module (and optionally optimizer) state to and from bytes, through torch's archives.
std::string SaveModuleBytes(torch::nn::Module& module, torch::optim::Optimizer* optimizer = nullptr);
// Corruption naming `source` when the bytes are not a matching archive.
Status LoadModuleBytes(const std::string& bytes, const std::string& source,
                       torch::nn::Module& module, torch::optim::Optimizer* optimizer = nullptr);

// Sets the learning rate of every parameter group.
void SetLearningRate(torch::optim::Adam& optimizer, double lr);

}  // namespace vabs::jobs
