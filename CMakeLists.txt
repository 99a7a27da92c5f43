cmake_minimum_required(VERSION 3.25)
project(covlm VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(COVLM_WERROR "Treat warnings as errors" ON)
set(COVLM_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion
    -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual)
if(COVLM_WERROR)
  list(APPEND COVLM_WARNINGS -Werror)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(simdjson REQUIRED)
find_package(CLI11 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(SQLite3 REQUIRED)
find_package(GTest REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(CURL REQUIRED)
# The VLM client tests run a real HTTP server; Debian's cpp-httplib is a compiled library whose
# pkg-config flags (SSL, zlib, brotli) must match how it was built.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

configure_file(cli/version.h.in ${CMAKE_BINARY_DIR}/generated/covlm/version.h @ONLY)

# One library per module, linked in the direction data flows (docs/architecture.md). Each
# module's files are the globs below; tests/check_module_deps.cmake fails the suite when a file
# includes a header of a module its library does not link.
set(COVLM_MODULE_GRAPH "")
function(covlm_module name)
  cmake_parse_arguments(M "" "" "GLOBS;EXCLUDE;LINKS;EXTERNAL" ${ARGN})
  set(files "")
  foreach(g ${M_GLOBS})
    file(GLOB found CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${g})
    list(APPEND files ${found})
  endforeach()
  foreach(x ${M_EXCLUDE})
    list(FILTER files EXCLUDE REGEX "${x}")
  endforeach()
  list(FILTER files EXCLUDE REGEX "_test\\.cpp$")
  set(sources ${files})
  list(FILTER sources INCLUDE REGEX "\\.cpp$")
  add_library(covlm_${name} STATIC ${sources})
  target_include_directories(covlm_${name} PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
  target_compile_options(covlm_${name} PRIVATE ${COVLM_WARNINGS})
  set(links "")
  foreach(l ${M_LINKS})
    list(APPEND links covlm_${l})
  endforeach()
  target_link_libraries(covlm_${name} PUBLIC ${links} ${M_EXTERNAL})
  string(REPLACE ";" " " files_str "${files}")
  string(REPLACE ";" " " links_str "${M_LINKS}")
  set_property(GLOBAL APPEND_STRING PROPERTY COVLM_MODULE_GRAPH
      "set(MODULE_${name}_FILES ${files_str})\nset(MODULE_${name}_LINKS ${links_str})\nlist(APPEND MODULES ${name})\n")
endfunction()

# Eigen and OpenCV headers trip our stricter warnings; they are system headers to us.
include_directories(SYSTEM ${OpenCV_INCLUDE_DIRS})

covlm_module(util GLOBS builder/util/*.cpp builder/util/*.h builder/paths.cpp builder/paths.h
    EXTERNAL nlohmann_json::nlohmann_json OpenSSL::Crypto Threads::Threads)
# Absolute paths are compiled into the one file that needs them, so the other objects do not
# depend on where the checkout lives.
set_source_files_properties(builder/paths.cpp PROPERTIES COMPILE_DEFINITIONS
    COVLM_DEFAULT_TEMPLATES_DIR="${CMAKE_SOURCE_DIR}/templates")
covlm_module(geometry GLOBS builder/geometry/*.cpp builder/geometry/*.h LINKS util
    EXTERNAL Eigen3::Eigen)
covlm_module(spd GLOBS builder/spd/*.cpp builder/spd/*.h LINKS geometry util
    EXTERNAL simdjson::simdjson)
# The rules file, the sequence split and the key-frame rule: the parameters every layer reads.
covlm_module(rules GLOBS builder/rules.* builder/split.* builder/keyframes.* LINKS spd util)
covlm_module(synth GLOBS builder/synth/*.cpp builder/synth/*.h LINKS spd geometry rules util
    EXTERNAL ${OpenCV_LIBS})
covlm_module(layers GLOBS builder/layers/*.cpp builder/layers/*.h LINKS spd geometry rules util)
covlm_module(checks GLOBS builder/checks/*.cpp builder/checks/*.h LINKS rules util)
# The audit's sampling is pure arithmetic on item ids; the audit database stores its draws.
covlm_module(audit_sample GLOBS review/audit/audit_sample.* LINKS util)
covlm_module(db GLOBS db/*.cpp db/*.h LINKS layers checks rules audit_sample util
    EXTERNAL SQLite::SQLite3)
covlm_module(frame GLOBS builder/frame/*.cpp builder/frame/*.h LINKS db layers checks rules util)
covlm_module(vlm GLOBS builder/vlm/*.cpp builder/vlm/*.h LINKS util
    EXTERNAL CURL::libcurl ${OpenCV_LIBS})
covlm_module(drafts GLOBS builder/drafts/*.cpp builder/drafts/*.h
    LINKS frame vlm checks db layers rules util)
covlm_module(build GLOBS builder/build.* LINKS drafts layers spd db rules util)
covlm_module(review_audit GLOBS review/audit/*.cpp review/audit/*.h EXCLUDE "/audit_sample\\."
    LINKS audit_sample db util EXTERNAL ${OpenCV_LIBS})
covlm_module(exports GLOBS exports/*.cpp exports/*.h LINKS drafts frame db eval layers spd rules util
    EXTERNAL ${OpenCV_LIBS})
covlm_module(eval GLOBS eval/*.cpp eval/*.h LINKS layers util)
# `covlm eval run|report`: a model on the benchmark through the VLM client, scored by eval/.
covlm_module(eval_run GLOBS eval/run/*.cpp eval/run/*.h LINKS eval vlm db util EXTERNAL ${OpenCV_LIBS})

# Review sheets: Dear ImGui's OpenGL3 backend (Debian builds it into libimgui for desktop GL)
# on an EGL surfaceless context offscreen, or in a GLFW window.
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
pkg_check_modules(IMGUI REQUIRED IMPORTED_TARGET imgui)
pkg_check_modules(GLFW REQUIRED IMPORTED_TARGET glfw3)
covlm_module(review_sheet GLOBS review/sheet/*.cpp review/sheet/*.h
    LINKS drafts frame checks db rules util
    EXTERNAL PkgConfig::IMGUI OpenGL::EGL OpenGL::OpenGL ${OpenCV_LIBS})
covlm_module(review_window GLOBS review/window/*.cpp review/window/*.h
    LINKS review_sheet drafts frame db layers util EXTERNAL PkgConfig::GLFW)

file(GLOB COVLM_CLI_SOURCES CONFIGURE_DEPENDS cli/*.cpp)
add_executable(covlm ${COVLM_CLI_SOURCES})
target_compile_options(covlm PRIVATE ${COVLM_WARNINGS})
set(COVLM_CLI_LINKS build drafts synth spd db eval eval_run exports review_audit review_sheet review_window)
foreach(l ${COVLM_CLI_LINKS})
  target_link_libraries(covlm PRIVATE covlm_${l})
endforeach()
target_link_libraries(covlm PRIVATE CLI11::CLI11)
file(GLOB COVLM_CLI_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/cli/*.cpp ${CMAKE_SOURCE_DIR}/cli/*.h)
string(REPLACE ";" " " cli_files_str "${COVLM_CLI_FILES}")
string(REPLACE ";" " " cli_links_str "${COVLM_CLI_LINKS}")
set_property(GLOBAL APPEND_STRING PROPERTY COVLM_MODULE_GRAPH
    "set(MODULE_cli_FILES ${cli_files_str})\nset(MODULE_cli_LINKS ${cli_links_str})\nlist(APPEND MODULES cli)\n")
get_property(COVLM_MODULE_GRAPH_TEXT GLOBAL PROPERTY COVLM_MODULE_GRAPH)
file(WRITE ${CMAKE_BINARY_DIR}/module_graph.cmake "${COVLM_MODULE_GRAPH_TEXT}")

enable_testing()
file(GLOB COVLM_TEST_SOURCES CONFIGURE_DEPENDS tests/*.cpp)
add_executable(covlm_tests ${COVLM_TEST_SOURCES})
target_compile_options(covlm_tests PRIVATE ${COVLM_WARNINGS})
target_link_libraries(covlm_tests PRIVATE covlm_build covlm_drafts covlm_synth covlm_exports covlm_eval covlm_eval_run
    covlm_review_audit covlm_review_window GTest::gtest GTest::gtest_main
    PkgConfig::HTTPLIB)
# The tests' paths live in one generated header; only the files that include it depend on them.
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/generated/covlm/test_paths.h CONTENT
"#pragma once
#define COVLM_BINARY \"$<TARGET_FILE:covlm>\"
#define COVLM_SHARED_DIR \"${CMAKE_SOURCE_DIR}/../shared\"
#define COVLM_SOURCE_DIR \"${CMAKE_SOURCE_DIR}\"
")
add_dependencies(covlm_tests covlm)
include(GoogleTest)
gtest_discover_tests(covlm_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
add_test(NAME ModuleDependencies COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
    -DGRAPH=${CMAKE_BINARY_DIR}/module_graph.cmake -P ${CMAKE_SOURCE_DIR}/tests/check_module_deps.cmake)

# `benches` builds them all (scripts/build.sh benches); the test suite does not need them.
file(GLOB COVLM_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
add_custom_target(benches)
foreach(src ${COVLM_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  add_dependencies(benches ${name})
  target_compile_options(${name} PRIVATE ${COVLM_WARNINGS})
  # bench_vlm runs a loopback server, as the client tests do.
  target_link_libraries(${name} PRIVATE covlm_build covlm_drafts covlm_synth covlm_exports covlm_eval covlm_eval_run
      covlm_review_audit covlm_review_window CLI11::CLI11 PkgConfig::HTTPLIB)
endforeach()
