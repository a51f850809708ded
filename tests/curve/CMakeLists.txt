# CURVE key files, allow-lists and the ZAP handler over real ZeroMQ sockets on loopback.
add_executable(curve_tests
  curve_keys_test.cc
  curve_auth_test.cc)
target_link_libraries(curve_tests PRIVATE vabs_coordinator vabs_shared vabs_transport
                      GTest::gtest_main)
gtest_discover_tests(curve_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)
