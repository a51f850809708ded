# End-to-end tests of the orchestrator: real `vabs` processes on loopback. Label "e2e".
add_executable(e2e_tests orchestrator_test.cc crash_test.cc cluster_security_test.cc
               long_jobs_test.cc kill_schedule_test.cc faults_test.cc subprocess_test.cc)
target_link_libraries(e2e_tests PRIVATE vabs_shared vabs_results vabs_coordinator vabs_transport
                      nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(e2e_tests PRIVATE VABS_BINARY="$<TARGET_FILE:vabs>")
add_dependencies(e2e_tests vabs)
gtest_discover_tests(e2e_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS e2e TIMEOUT 120
                     TEST_FILTER "-LongJobs.DispatchBenchEndsEveryTime")
# 20 dispatch benches in a row (a hang would show in a few of them): longer than the others.
add_test(NAME LongJobs.DispatchBenchEndsEveryTime
         COMMAND e2e_tests --gtest_filter=LongJobs.DispatchBenchEndsEveryTime)
set_tests_properties(LongJobs.DispatchBenchEndsEveryTime PROPERTIES LABELS e2e TIMEOUT 900)

# The smoke study (studies/smoke.textproto): every real job kind end to end, a few minutes.
add_executable(e2e_smoke_tests smoke_study_test.cc)
target_link_libraries(e2e_smoke_tests PRIVATE vabs_shared SQLite::SQLite3 GTest::gtest_main)
target_include_directories(e2e_smoke_tests PRIVATE ${CMAKE_SOURCE_DIR})
target_compile_definitions(e2e_smoke_tests PRIVATE VABS_BINARY="$<TARGET_FILE:vabs>"
                           VABS_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
add_dependencies(e2e_smoke_tests vabs)
gtest_discover_tests(e2e_smoke_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS e2e TIMEOUT 600)

# The learning jobs with real data through `vabs local`: a tiny study at 64x32.
add_executable(e2e_learning_tests learning_test.cc)
target_link_libraries(e2e_learning_tests PRIVATE vabs_results vabs_jobs_data GTest::gtest_main)
target_compile_definitions(e2e_learning_tests PRIVATE VABS_BINARY="$<TARGET_FILE:vabs>")
add_dependencies(e2e_learning_tests vabs)
gtest_discover_tests(e2e_learning_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS e2e TIMEOUT 300)
