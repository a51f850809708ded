# sim_tests: the simulator's world (towns, traffic, ego, planner, expert, NoCrash).
add_executable(sim_tests
  town_test.cc
  world_test.cc
  planner_test.cc
  nocrash_test.cc
  fairness_test.cc)
target_link_libraries(sim_tests PRIVATE vabs_sim GTest::gtest_main)
gtest_discover_tests(sim_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)

# The expert's NoCrash calibration over all routes x densities of both towns (in process, about
# ten seconds: label "slow").
add_executable(sim_e2e_tests calibration_test.cc)
target_link_libraries(sim_e2e_tests PRIVATE vabs_sim GTest::gtest_main)
gtest_discover_tests(sim_e2e_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS slow)

# The camera renderer: labels, boxes, occlusion, weathers, rasteriser vs reference.
add_executable(sim_render_tests render_test.cc weather_test.cc)
target_link_libraries(sim_render_tests PRIVATE vabs_sim_tools vabs_sim GTest::gtest_main)
gtest_discover_tests(sim_render_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)

# The expert's fairness measurement: its NoCrash table with collisions while standing, red lights
# run and actor overlaps (a tool, not a test: `build/tests/sim/sim_fairness_report --help`).
add_executable(sim_fairness_report fairness_report.cc)
target_link_libraries(sim_fairness_report PRIVATE vabs_sim)
