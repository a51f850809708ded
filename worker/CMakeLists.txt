# vabs_worker: the ZeroMQ client loop, heartbeat thread and job runner.
add_library(vabs_worker STATIC
  worker.cc
  commands.cc)
add_library(vabs::worker ALIAS vabs_worker)
target_link_libraries(vabs_worker PUBLIC vabs_shared PRIVATE vabs_jobs vabs_transport)
target_link_libraries(vabs_worker PRIVATE CLI11::CLI11)
