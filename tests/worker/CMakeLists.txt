add_executable(worker_tests jobs_test.cc)
target_link_libraries(worker_tests PRIVATE vabs_jobs vabs_shared GTest::gtest_main)
gtest_discover_tests(worker_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
