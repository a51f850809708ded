# The vabs binary as a user meets it: error paths (exit code and message), documented
# commands as written, replays and video frames. Real processes; each test takes seconds.
find_package(JPEG REQUIRED)
add_executable(cli_tests cli_test.cc cli_study_test.cc)
target_link_libraries(cli_tests PRIVATE vabs_shared SQLite::SQLite3 JPEG::JPEG ${OpenCV_LIBS}
                      nlohmann_json::nlohmann_json GTest::gtest_main)
target_include_directories(cli_tests PRIVATE ${CMAKE_SOURCE_DIR} ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(cli_tests PRIVATE VABS_BINARY="$<TARGET_FILE:vabs>")
add_dependencies(cli_tests vabs)
gtest_discover_tests(cli_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS e2e TIMEOUT 120)
