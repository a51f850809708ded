# vabs_coordinator: study spec -> job DAG, scheduler, ZeroMQ broker, local mode.
# Links neither torch nor the simulator (DESIGN §1).
add_library(vabs_coordinator STATIC
  commands.cc
  study_plan.cc
  state_store.cc
  coordinator.cc
  study_status.cc
  serve.cc)
add_library(vabs::coordinator ALIAS vabs_coordinator)
target_link_libraries(vabs_coordinator PUBLIC vabs_shared PRIVATE vabs_results PkgConfig::ZMQ)
# CURVE keys, socket setup, ZAP allow-list handler and `vabs keygen` (issue 6).
target_sources(vabs_coordinator PRIVATE curve_auth.cc)
target_link_libraries(vabs_coordinator PRIVATE nlohmann_json::nlohmann_json)
