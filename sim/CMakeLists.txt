# vabs_sim: the embedded driving simulator and the NoCrash protocol.
# The data files are compiled in: the binary reads nothing from sim/data at run time.
#
# Public headers (what other folders include; docs/simulator.md):
#   town.h world.h planner.h expert.h nocrash.h camera.h classes.h
#   weather.h (the 15 weathers), scene.h (the renderer's primitives), mjpeg_avi.h (AVI writer),
#   render_scenes.h (canonical scenes for tests and benchmarks)
# Internal to sim/ (included by sim/ sources and sim/'s own tests only):
#   geometry.h embedded_data.h render.h weather_contrast.h map_draw.h
# The command-line tools (`vabs sim ...`: commands.h, render_commands.h) are the separate
# target vabs_sim_tools below.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/data/towns.json VABS_TOWNS_JSON)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/data/routes.json VABS_ROUTES_JSON)
configure_file(data/embedded_data.cc.in ${CMAKE_CURRENT_BINARY_DIR}/embedded_data.cc @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS data/towns.json data/routes.json)

add_library(vabs_sim STATIC
  classes.cc
  geometry.cc
  town.cc
  planner.cc
  world.cc
  world_traffic.cc
  world_pedestrians.cc
  expert.cc
  nocrash.cc
  weather_contrast.cc
  mjpeg_avi.cc
  ${CMAKE_CURRENT_BINARY_DIR}/embedded_data.cc)
add_library(vabs::sim ALIAS vabs_sim)
target_link_libraries(vabs_sim PUBLIC vabs_shared Eigen3::Eigen PRIVATE ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(vabs_sim PRIVATE ${OpenCV_INCLUDE_DIRS})

# The camera renderer: scene primitives, rasteriser, reference ray caster, shading.
target_sources(vabs_sim PRIVATE
  scene.cc
  weather.cc
  render.cc
  render_reference.cc
  render_shade.cc
  render_scenes.cc)
# The per-pixel loops gain ~10% from -O3 (vectorised colour conversion); measured with
# `vabs bench render`.
set_source_files_properties(render.cc render_shade.cc PROPERTIES COMPILE_OPTIONS "-O3")

# vabs_sim_tools: `vabs sim <episode|nocrash|map|routes|render|video|weathers>`, the simulator's
# command-line tools (CLI11 flags, PNG/JSON output) over the library's public headers.
add_library(vabs_sim_tools STATIC
  commands.cc
  render_commands.cc
  weather_commands.cc
  map_draw.cc)
add_library(vabs::sim_tools ALIAS vabs_sim_tools)
target_link_libraries(vabs_sim_tools PUBLIC vabs_sim
                      PRIVATE CLI11::CLI11 ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(vabs_sim_tools PRIVATE ${OpenCV_INCLUDE_DIRS})
