add_executable(coordinator_tests study_plan_test.cc study_traffic_test.cc progress_test.cc
                                 scheduler_test.cc adaptive_seeds_test.cc study_estimate_test.cc
                                 job_table_test.cc dispatcher_test.cc dispatcher_workers_test.cc
                                 peer_guard_test.cc)
target_link_libraries(coordinator_tests PRIVATE vabs_coordinator vabs_results vabs_shared
                      vabs_transport GTest::gtest_main)
target_include_directories(coordinator_tests PRIVATE ${PROJECT_SOURCE_DIR})
gtest_discover_tests(coordinator_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
