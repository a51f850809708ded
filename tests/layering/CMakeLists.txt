# Layering (docs/design.md): the coordinator links neither torch nor the simulator, the
# worker does not link the coordinator, and neither the simulator nor the results library
# links ZeroMQ (shared/CMakeLists.txt: vabs_transport). The link closure of each library is written at
# configure time (every target exists by now: tests/ is added last); the test reads it.
function(vabs_link_closure target out_var)
  set(seen "")
  set(stack ${target})
  while(stack)
    list(POP_BACK stack t)
    if(t IN_LIST seen)
      continue()
    endif()
    list(APPEND seen ${t})
    if(NOT TARGET ${t})
      continue()
    endif()
    get_target_property(aliased ${t} ALIASED_TARGET)
    if(aliased)
      list(APPEND stack ${aliased})
      continue()
    endif()
    get_target_property(type ${t} TYPE)
    set(deps "")
    if(NOT type STREQUAL "INTERFACE_LIBRARY")
      get_target_property(direct ${t} LINK_LIBRARIES)
      if(direct)
        list(APPEND deps ${direct})
      endif()
    endif()
    get_target_property(iface ${t} INTERFACE_LINK_LIBRARIES)
    if(iface)
      list(APPEND deps ${iface})
    endif()
    foreach(d ${deps})
      # $<LINK_ONLY:x> (private deps of static libraries) still links x.
      string(REGEX REPLACE "^\\$<LINK_ONLY:(.*)>$" "\\1" d "${d}")
      if(d MATCHES "^\\$<")
        continue()
      endif()
      list(APPEND stack ${d})
    endforeach()
  endwhile()
  list(REMOVE_ITEM seen ${target})
  # Name each target with the folder that defines it, so a coordinator library under
  # another name is caught too.
  set(named "")
  foreach(t ${seen})
    set(dir "")
    if(TARGET ${t})
      get_target_property(imported ${t} IMPORTED)
      if(NOT imported)
        get_target_property(dir ${t} SOURCE_DIR)
        file(RELATIVE_PATH dir ${CMAKE_SOURCE_DIR} ${dir})
      endif()
    endif()
    list(APPEND named "${t}@${dir}")
  endforeach()
  set(${out_var} "${named}" PARENT_SCOPE)
endfunction()

vabs_link_closure(vabs_coordinator coordinator_links)
vabs_link_closure(vabs_worker worker_links)
vabs_link_closure(vabs_sim sim_links)
vabs_link_closure(vabs_results results_links)
set(closure_file ${CMAKE_CURRENT_BINARY_DIR}/link_closure.cmake)
file(WRITE ${closure_file}
     "set(coordinator_links \"${coordinator_links}\")\nset(worker_links \"${worker_links}\")\n"
     "set(sim_links \"${sim_links}\")\nset(results_links \"${results_links}\")\n")
add_test(NAME layering
         COMMAND ${CMAKE_COMMAND} -DCLOSURE=${closure_file}
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layering.cmake)
set_tests_properties(layering PROPERTIES LABELS unit)
# The built coordinator executable, as the loader sees it.
add_test(NAME coordinator_binary_links_no_torch
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_coordinator_binary.sh
                 $<TARGET_FILE:vabs-coordinator>)
set_tests_properties(coordinator_binary_links_no_torch PROPERTIES LABELS e2e)
