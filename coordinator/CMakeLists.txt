# vabs_coordinator: study spec -> job DAG, scheduler, ZeroMQ broker, local mode.
# Links neither torch nor the simulator (docs/design.md).
add_library(vabs_coordinator STATIC
  commands.cc
  study_plan.cc
  study_validate.cc
  cost_model.cc
  study_estimate.cc
  adaptive_seeds.cc
  job_table.cc
  dispatcher.cc
  dispatcher_schedule.cc
  peer_guard.cc
  coordinator.cc
  study_status.cc
  serve.cc)
add_library(vabs::coordinator ALIAS vabs_coordinator)
target_link_libraries(vabs_coordinator PUBLIC vabs_shared PRIVATE vabs_results vabs_transport)
target_link_libraries(vabs_coordinator PRIVATE nlohmann_json::nlohmann_json)
# CURVE server side (ZAP allow-list handler, handshake monitor) and `vabs keygen`; the key
# functions and the client side are in shared/curve_client.h, so the worker never links this.
target_sources(vabs_coordinator PRIVATE curve_auth.cc)
target_link_libraries(vabs_coordinator PRIVATE CLI11::CLI11)
