// gtest's main for the test programs that train or run torch in process: OpenBLAS's kernels
// pinned first (shared/blas_kernels.h), as in the vabs binary, so that the pinned training
// outputs are those of every machine.
#include <gtest/gtest.h>

#include "shared/blas_kernels.h"

int main(int argc, char** argv) {
  vabs::PinBlasKernels(argv);
  testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
