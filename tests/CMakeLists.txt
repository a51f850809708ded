# Test suites, one gtest binary per module, all through CTest. Slow end-to-end tests carry
# the label "e2e" (ctest -L e2e / -LE e2e).
add_subdirectory(shared)
add_subdirectory(sim)
add_subdirectory(results)
add_subdirectory(jobs)
add_subdirectory(browser)
add_subdirectory(curve)
add_subdirectory(deploy)
add_subdirectory(coordinator)
add_subdirectory(worker)
add_subdirectory(e2e)
add_subdirectory(layering)
add_subdirectory(cli)
