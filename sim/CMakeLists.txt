# vabs_sim: the embedded driving simulator and the NoCrash protocol.
add_library(vabs_sim STATIC
  commands.cc)
add_library(vabs::sim ALIAS vabs_sim)
target_link_libraries(vabs_sim PUBLIC vabs_shared Eigen3::Eigen PRIVATE ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_include_directories(vabs_sim PRIVATE ${OpenCV_INCLUDE_DIRS})
