# vabs_coordinator: study spec -> job DAG, scheduler, ZeroMQ broker, local mode.
# Links neither torch nor the simulator (DESIGN §1).
add_library(vabs_coordinator STATIC
  commands.cc
  study_plan.cc
  cost_model.cc
  study_estimate.cc
  adaptive_seeds.cc
  state_store.cc
  coordinator.cc
  study_status.cc
  serve.cc)
add_library(vabs::coordinator ALIAS vabs_coordinator)
target_link_libraries(vabs_coordinator PUBLIC vabs_shared PRIVATE vabs_results PkgConfig::ZMQ)
target_link_libraries(vabs_coordinator PRIVATE nlohmann_json::nlohmann_json)
# CURVE keys, socket setup, ZAP allow-list handler and `vabs keygen` (issue 6). Its own small
# library: the worker needs the client half and must not link the coordinator.
add_library(vabs_curve STATIC curve_auth.cc)
add_library(vabs::curve ALIAS vabs_curve)
target_link_libraries(vabs_curve PUBLIC vabs_shared PkgConfig::ZMQ
                      PRIVATE nlohmann_json::nlohmann_json)
if(TARGET CLI11::CLI11)
  target_link_libraries(vabs_curve PRIVATE CLI11::CLI11)
endif()
target_link_libraries(vabs_coordinator PUBLIC vabs_curve)
