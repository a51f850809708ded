# vabs_bench: `vabs bench ...`, benchmarks of the real code paths, printing JSON lines.
add_library(vabs_bench STATIC
  commands.cc
  bench_sim.cc
  bench_render.cc
  bench_perception.cc
  python_baseline.cc)
add_library(vabs::bench ALIAS vabs_bench)
target_link_libraries(vabs_bench PUBLIC vabs_shared PRIVATE vabs_coordinator vabs_sim nlohmann_json::nlohmann_json)
# `vabs bench dispatch` (orchestrator issue): simulated workers speak the wire protocol.
target_sources(vabs_bench PRIVATE bench_dispatch.cc)
target_link_libraries(vabs_bench PRIVATE vabs_transport)
# `vabs bench train` / `vabs bench eval` (policy issue): the learning jobs' real code paths.
target_sources(vabs_bench PRIVATE bench_learning.cc)
# `vabs bench perception`: the measurement lives in jobs/, torch stays there.
target_link_libraries(vabs_bench PRIVATE vabs_jobs)
# `vabs bench collect`: the real collect job, peak RSS per size.
target_sources(vabs_bench PRIVATE bench_collect.cc)
