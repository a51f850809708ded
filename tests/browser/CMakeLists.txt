# The browser test (label "browser;e2e"): headless Chromium over the dashboard of a study in
# progress; screenshots land in <build>/Testing/browser/.
add_test(NAME browser_dashboard
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run.sh $<TARGET_FILE:vabs>
                 $<TARGET_FILE:vabs_results_fixture> ${CMAKE_BINARY_DIR}/Testing/browser)
set_tests_properties(browser_dashboard PROPERTIES LABELS "browser;e2e" TIMEOUT 180)
