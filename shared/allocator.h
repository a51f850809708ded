// glibc's malloc tuned for a process that trains networks: keep freed memory for reuse.
//
// A training step allocates and frees tensors of a few to tens of megabytes. By default glibc
// serves the largest from mmap and gives freed memory at the top of the heap back to the
// kernel, so every step faults its buffers in anew: two trainings side by side spent 40–90 s
// of CPU in the kernel, against 4 s with the memory kept (`vabs local` of two priv6 trainings,
// docs/benchmarks.md). The arithmetic is unchanged: the same weights and episodes, byte for
// byte.
#pragma once

namespace vabs {

// Raises the mmap threshold to its maximum (32 MiB), keeps up to 2 GiB of freed memory at the
// top of the heap, and grows the heap 256 MiB at a time. Call it first in main(); settings a
// user made with MALLOC_MMAP_THRESHOLD_, MALLOC_TRIM_THRESHOLD_ or MALLOC_TOP_PAD_ are kept.
void KeepFreedMemory();

}  // namespace vabs
