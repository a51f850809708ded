# Results tests: statistics (golden against the paper), schema migrations, reports and the
# dashboard, over one shared fixture study (study_fixture.h).
add_library(results_test_fixture STATIC study_fixture.cc)
target_link_libraries(results_test_fixture PUBLIC vabs_results vabs_shared)

# Writes the fixture study to a file: for the browser test and for trying the report by hand.
add_executable(vabs_results_fixture fixture_main.cc)
target_link_libraries(vabs_results_fixture PRIVATE results_test_fixture)

add_executable(results_tests
  statistics_test.cc
  schema_test.cc
  schedule_test.cc
  report_test.cc
  dashboard_test.cc
  cost_table_test.cc
  state_store_test.cc)
target_link_libraries(results_tests PRIVATE results_test_fixture vabs_results SQLite::SQLite3
                      $<IF:$<TARGET_EXISTS:httplib::httplib>,httplib::httplib,PkgConfig::HTTPLIB>
                      GTest::gtest_main)
gtest_discover_tests(results_tests DISCOVERY_TIMEOUT 30 PROPERTIES LABELS unit)

# The report command end to end, as a user runs it.
add_test(NAME report_cli
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_cli_test.sh $<TARGET_FILE:vabs>
                 $<TARGET_FILE:vabs_results_fixture>)
set_tests_properties(report_cli PROPERTIES LABELS "e2e" TIMEOUT 60)

# `vabs cost` as a user runs it (the binary as a child process).
add_test(NAME cost_cli
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cost_cli_test.sh $<TARGET_FILE:vabs>
                 ${CMAKE_SOURCE_DIR})
set_tests_properties(cost_cli PROPERTIES LABELS "e2e" TIMEOUT 60)
