// gtest's main for the test programs that train or run torch in process: OpenBLAS's kernels
// pinned first (shared/blas_kernels.h), as in the vabs binary, so that the pinned training
// outputs are those of every machine; malloc keeps freed memory, as in the vabs binary.
#include <gtest/gtest.h>

#include "shared/allocator.h"
#include "shared/blas_kernels.h"

int main(int argc, char** argv) {
  vabs::PinBlasKernels(argv);
  vabs::KeepFreedMemory();
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
