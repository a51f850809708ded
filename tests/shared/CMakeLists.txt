add_executable(shared_tests
  hash_test.cc
  rng_test.cc
  textproto_test.cc
  job_key_test.cc
  exit_code_test.cc)
target_link_libraries(shared_tests PRIVATE vabs_shared GTest::gtest_main)
gtest_discover_tests(shared_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
# Orchestrator: wire codec and artifact store.
target_sources(shared_tests PRIVATE wire_test.cc artifact_store_test.cc)
