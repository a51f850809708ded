add_executable(worker_tests jobs_test.cc worker_test.cc)
target_link_libraries(worker_tests PRIVATE vabs_worker vabs_jobs vabs_shared vabs_transport
                      PkgConfig::ZMQ vabs_pinned_gtest_main)
target_include_directories(worker_tests PRIVATE ${PROJECT_SOURCE_DIR})
gtest_discover_tests(worker_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
