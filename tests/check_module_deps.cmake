# Fails when the module graph has a cycle, when a source file belongs to no module, or when a file
# includes a header of a module its library does not link (directly or through the modules it
# links). Run by CTest as `ModuleDependencies`; the graph is written by CMakeLists.txt.
cmake_minimum_required(VERSION 3.25)
include(${GRAPH})

set(errors "")

# Which module owns each file.
foreach(m ${MODULES})
  foreach(f ${MODULE_${m}_FILES})
    file(RELATIVE_PATH rel ${SOURCE_DIR} ${f})
    if(DEFINED OWNER_${rel})
      list(APPEND errors "${rel} is in two modules: ${OWNER_${rel}} and ${m}")
    endif()
    set(OWNER_${rel} ${m})
  endforeach()
endforeach()

# Every module's transitive links; a module reaching itself is a cycle.
foreach(m ${MODULES})
  set(closure ${MODULE_${m}_LINKS})
  set(frontier ${MODULE_${m}_LINKS})
  while(frontier)
    set(next "")
    foreach(d ${frontier})
      foreach(dd ${MODULE_${d}_LINKS})
        if(NOT dd IN_LIST closure)
          list(APPEND closure ${dd})
          list(APPEND next ${dd})
        endif()
      endforeach()
    endforeach()
    set(frontier ${next})
  endwhile()
  if(m IN_LIST closure)
    list(APPEND errors "module ${m} depends on itself (a cycle in its links)")
  endif()
  set(CLOSURE_${m} ${closure})
endforeach()

# Every project source file belongs to a module.
file(GLOB_RECURSE all_files RELATIVE ${SOURCE_DIR}
     ${SOURCE_DIR}/builder/*.h ${SOURCE_DIR}/builder/*.cpp ${SOURCE_DIR}/db/*.h ${SOURCE_DIR}/db/*.cpp
     ${SOURCE_DIR}/exports/*.h ${SOURCE_DIR}/exports/*.cpp ${SOURCE_DIR}/eval/*.h ${SOURCE_DIR}/eval/*.cpp
     ${SOURCE_DIR}/review/*.h ${SOURCE_DIR}/review/*.cpp ${SOURCE_DIR}/cli/*.h ${SOURCE_DIR}/cli/*.cpp)
foreach(rel ${all_files})
  if(NOT DEFINED OWNER_${rel})
    list(APPEND errors "${rel} belongs to no module: add its folder to a covlm_module() in CMakeLists.txt")
  endif()
endforeach()

# Every quoted include of a project header names a module the includer links.
set(checked 0)
foreach(rel ${all_files})
  if(NOT DEFINED OWNER_${rel})
    continue()
  endif()
  set(m ${OWNER_${rel}})
  file(STRINGS ${SOURCE_DIR}/${rel} lines REGEX "^[ \t]*#[ \t]*include[ \t]+\"")
  foreach(line ${lines})
    string(REGEX REPLACE "^[ \t]*#[ \t]*include[ \t]+\"([^\"]+)\".*" "\\1" inc "${line}")
    if(NOT EXISTS ${SOURCE_DIR}/${inc} OR NOT DEFINED OWNER_${inc})
      continue()  # a generated or system header
    endif()
    math(EXPR checked "${checked} + 1")
    set(target ${OWNER_${inc}})
    if(target STREQUAL m OR target IN_LIST CLOSURE_${m})
      continue()
    endif()
    list(APPEND errors "${rel} (module ${m}) includes ${inc} (module ${target}), which ${m} does not link")
  endforeach()
endforeach()

list(LENGTH MODULES n_modules)
list(LENGTH errors n_errors)
if(n_errors GREATER 0)
  foreach(e ${errors})
    message(STATUS "module-deps: ${e}")
  endforeach()
  message(FATAL_ERROR "module-deps: ${n_errors} problem(s) in ${n_modules} modules")
endif()
message(STATUS "module-deps: ${n_modules} modules, ${checked} includes checked, no cycle")
