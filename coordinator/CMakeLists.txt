# vabs_coordinator: study spec -> job DAG, scheduler, ZeroMQ broker, local mode.
# Links neither torch nor the simulator (DESIGN §1).
add_library(vabs_coordinator STATIC
  commands.cc)
add_library(vabs::coordinator ALIAS vabs_coordinator)
target_link_libraries(vabs_coordinator PUBLIC vabs_shared PRIVATE vabs_results PkgConfig::ZMQ)
