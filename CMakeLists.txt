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

# One library per top-level module; data flows builder -> db -> review -> exports.
file(GLOB_RECURSE COVLM_BUILDER_SOURCES CONFIGURE_DEPENDS builder/*.cpp db/*.cpp exports/*.cpp eval/*.cpp
     review/*.cpp)
list(FILTER COVLM_BUILDER_SOURCES EXCLUDE REGEX "_test\\.cpp$")
# The sheet renderer and the review window need a GL stack; they are a library of their own.
list(FILTER COVLM_BUILDER_SOURCES EXCLUDE REGEX "/review/(sheet|window)/")
add_library(covlm_core STATIC ${COVLM_BUILDER_SOURCES})
target_include_directories(covlm_core PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_compile_options(covlm_core PRIVATE ${COVLM_WARNINGS})
# Eigen and OpenCV headers trip our stricter warnings; they are system headers to us.
target_include_directories(covlm_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
# Absolute paths are compiled into the one file that needs them, so the other objects do not
# depend on where the checkout lives.
set_source_files_properties(builder/paths.cpp PROPERTIES COMPILE_DEFINITIONS
    COVLM_DEFAULT_TEMPLATES_DIR="${CMAKE_SOURCE_DIR}/templates")
target_link_libraries(covlm_core PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
    simdjson::simdjson OpenSSL::Crypto SQLite::SQLite3 ${OpenCV_LIBS} Threads::Threads
    CURL::libcurl)

# Review sheets: Dear ImGui's OpenGL3 backend (Debian builds it into libimgui for desktop GL)
# on an EGL surfaceless context offscreen, or in a GLFW window.
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
pkg_check_modules(IMGUI REQUIRED IMPORTED_TARGET imgui)
pkg_check_modules(GLFW REQUIRED IMPORTED_TARGET glfw3)
file(GLOB_RECURSE COVLM_SHEET_SOURCES CONFIGURE_DEPENDS review/sheet/*.cpp review/window/*.cpp)
add_library(covlm_sheet STATIC ${COVLM_SHEET_SOURCES})
target_compile_options(covlm_sheet PRIVATE ${COVLM_WARNINGS})
target_link_libraries(covlm_sheet PUBLIC covlm_core PkgConfig::IMGUI PkgConfig::GLFW
    PRIVATE OpenGL::EGL OpenGL::OpenGL)

file(GLOB COVLM_CLI_SOURCES CONFIGURE_DEPENDS cli/*.cpp)
add_executable(covlm ${COVLM_CLI_SOURCES})
target_compile_options(covlm PRIVATE ${COVLM_WARNINGS})
target_link_libraries(covlm PRIVATE covlm_core covlm_sheet CLI11::CLI11)

enable_testing()
file(GLOB COVLM_TEST_SOURCES CONFIGURE_DEPENDS tests/*.cpp)
add_executable(covlm_tests ${COVLM_TEST_SOURCES})
target_compile_options(covlm_tests PRIVATE ${COVLM_WARNINGS})
target_link_libraries(covlm_tests PRIVATE covlm_core covlm_sheet GTest::gtest GTest::gtest_main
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

file(GLOB COVLM_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
foreach(src ${COVLM_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_compile_options(${name} PRIVATE ${COVLM_WARNINGS})
  # bench_vlm runs a loopback server, as the client tests do.
  target_link_libraries(${name} PRIVATE covlm_core covlm_sheet CLI11::CLI11 PkgConfig::HTTPLIB)
endforeach()
