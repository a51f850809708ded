#include "shared/blas_kernels.h"

#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>

namespace vabs {

void PinBlasKernels(char** argv) {
  if (std::getenv("OPENBLAS_CORETYPE") != nullptr) return;
#if defined(__x86_64__)
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) return;
  if (setenv("OPENBLAS_CORETYPE", kBlasCoreType, 1) != 0) return;
  execv("/proc/self/exe", argv);
  // The exec failed: go on with the kernels OpenBLAS chose; the variable stays set for the
  // processes this one starts.
#else
  (void)argv;
#endif
}

const char* BlasCoreName() {
  using CoreName = char* (*)();
  const auto name = reinterpret_cast<CoreName>(dlsym(RTLD_DEFAULT, "openblas_get_corename"));
  const char* core = name != nullptr ? name() : nullptr;
  return core != nullptr ? core : "";
}

}  // namespace vabs
