// Small libtorch helpers shared by the training and inference jobs. Internal to jobs/.
#pragma once

#include <torch/torch.h>

#include <string>

#include "shared/status.h"

namespace vabs::jobs {

// Sets torch's intra-op threads for this job (OpenMP / OpenBLAS stay at one thread each: the
// `vabs` main sets OMP_NUM_THREADS / OPENBLAS_NUM_THREADS = 1 before anything starts).
void UseTorchThreads(int threads);

// Module (and optionally optimizer) state to and from bytes, through torch's archives.
std::string SaveModuleBytes(torch::nn::Module& module, torch::optim::Optimizer* optimizer = nullptr);
// Corruption naming `source` when the bytes are not a matching archive.
Status LoadModuleBytes(const std::string& bytes, const std::string& source,
                       torch::nn::Module& module, torch::optim::Optimizer* optimizer = nullptr);

// Sets the learning rate of every parameter group.
void SetLearningRate(torch::optim::Adam& optimizer, double lr);

}  // namespace vabs::jobs
