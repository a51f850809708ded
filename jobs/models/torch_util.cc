#include "jobs/models/torch_util.h"

#include <dlfcn.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <cstdlib>
#include <sstream>

#include "jobs/job.h"
#include "jobs/kinds.h"

namespace vabs::jobs {

void KeepTensorMemoryInProcess() {
#if defined(__GLIBC__)
  // glibc serves blocks above its mmap threshold (128 KiB, raised only as large blocks are
  // freed) with fresh mmaps and returns heap tops above 128 KiB to the kernel, so a training
  // step's activations and gradients (a few MiB each) are new pages every step: the kernel's
  // page faults and zeroing took 60 % of a perception training step. Blocks below
  // kTensorMmapThreshold now come from the heap, and kTensorTrimThreshold of freed heap stays
  // mapped for the next step (the process keeps its peak working set, which a training job
  // needs again anyway). A job's tensors live in its thread's own arena, whose heap grows in
  // small steps and gives pages back as it shrinks: with the two thresholds alone, two policy
  // trainings side by side still spent 30–41 s of CPU in the kernel, 4 s with heaps grown
  // kTensorTopPad at a time (docs/benchmarks.md). Set once; an operator's
  // MALLOC_MMAP_THRESHOLD_ / MALLOC_TRIM_THRESHOLD_ / MALLOC_TOP_PAD_ take precedence.
  static const bool once = [] {
    if (!std::getenv("MALLOC_MMAP_THRESHOLD_")) mallopt(M_MMAP_THRESHOLD, kTensorMmapThreshold);
    if (!std::getenv("MALLOC_TRIM_THRESHOLD_")) mallopt(M_TRIM_THRESHOLD, kTensorTrimThreshold);
    if (!std::getenv("MALLOC_TOP_PAD_")) mallopt(M_TOP_PAD, kTensorTopPad);
    return true;
  }();
  (void)once;
#endif
}

void UseTorchThreads(int threads) {
  KeepTensorMemoryInProcess();
  // OpenBLAS reads OPENBLAS_NUM_THREADS when it loads, before main: set it at run time (the
  // symbol exists only when libtorch links OpenBLAS, hence dlsym).
  static const bool blas_single = [] {
    using SetThreads = void (*)(int);
    if (auto f = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) f(1);
    return true;
  }();
  (void)blas_single;
  threads = std::max(1, threads);
  if (torch::get_num_threads() != threads) torch::set_num_threads(threads);
}

void SetComputeThreads(int threads) { UseTorchThreads(threads); }

Status CheckComputeDevice(const std::string& device) {
  try {
    const torch::Device d(device);
    if (d.is_cpu()) return Status::Ok();
    if (d.is_cuda()) {
      if (!torch::cuda::is_available()) {
        return Status::FailedPrecondition(
            "--device " + device + ": this build's libtorch has no usable CUDA (Debian's "
            "libtorch-dev is CPU-only); rebuild with deploy/build.sh -DTorch_DIR=<a CUDA "
            "libtorch>/share/cmake/Torch, or use --device cpu");
      }
      if (d.has_index() && d.index() >= static_cast<int>(torch::cuda::device_count())) {
        return Status::InvalidArgument("--device " + device + ": only " +
                                       std::to_string(torch::cuda::device_count()) +
                                       " CUDA devices");
      }
      return Status::Ok();
    }
  } catch (const std::exception&) {
  }
  return Status::InvalidArgument("--device " + device + ": not a device; use cpu, cuda or cuda:N");
}

std::string SaveModuleBytes(torch::nn::Module& module, torch::optim::Optimizer* optimizer) {
  torch::serialize::OutputArchive model_archive;
  module.save(model_archive);
  torch::serialize::OutputArchive archive;
  archive.write("model", model_archive);
  if (optimizer != nullptr) {
    torch::serialize::OutputArchive optim_archive;
    optimizer->save(optim_archive);
    archive.write("optimizer", optim_archive);
  }
  std::ostringstream out;
  archive.save_to(out);
  return out.str();
}

Status LoadModuleBytes(const std::string& bytes, const std::string& source,
                       torch::nn::Module& module, torch::optim::Optimizer* optimizer) {
  try {
    std::istringstream in(bytes);
    torch::serialize::InputArchive archive;
    archive.load_from(in);
    torch::serialize::InputArchive model_archive;
    if (!archive.try_read("model", model_archive)) {
      return Status::Corruption(source + ": the model file holds no weights");
    }
    module.load(model_archive);
    if (optimizer != nullptr) {
      torch::serialize::InputArchive optim_archive;
      if (!archive.try_read("optimizer", optim_archive)) {
        return Status::Corruption(source + ": the checkpoint holds no optimizer state");
      }
      optimizer->load(optim_archive);
    }
  } catch (const std::exception& e) {
    std::string what = e.what();
    if (what.size() > 300) what = what.substr(0, 300) + "…";
    return Status::Corruption(source + ": weights do not load (" + what + ")");
  }
  return Status::Ok();
}

void SetLearningRate(torch::optim::Adam& optimizer, double lr) {
  for (auto& group : optimizer.param_groups()) {
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
  }
}

}  // namespace vabs::jobs
