// One BLAS kernel set on every x86-64 machine, so that a training gives the same weights on
// every CPU generation (docs/learning.md, "Determinism and resume").
//
// OpenBLAS picks its kernels for the CPU it finds when it loads (before main): on an AVX-512
// machine its sgemm sums in another order than on an AVX2 one, and a policy trained from the
// same seed on the same data comes out different, enough to change which routes it drives.
// OPENBLAS_CORETYPE fixes the choice, but only if it is in the environment when the library
// loads.
#pragma once

namespace vabs {

// The kernel set vabs pins: Haswell's (AVX2 + FMA), the newest that every x86-64 machine of
// the last decade runs.
inline constexpr char kBlasCoreType[] = "Haswell";

// When OPENBLAS_CORETYPE is unset and the CPU has AVX2 and FMA: sets it to kBlasCoreType and
// executes this program again with the same arguments (so that OpenBLAS loads with it). Returns
// when it is already set (a user's choice is kept), on a CPU without AVX2, or if the exec
// fails (the program then runs with OpenBLAS's own choice). Call it first in main().
void PinBlasKernels(char** argv);

// The kernel set the loaded OpenBLAS runs ("Haswell", "SkylakeX", …), or "" when the process
// has no OpenBLAS (the coordinator) or it does not say.
const char* BlasCoreName();

}  // namespace vabs
