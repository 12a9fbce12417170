# Purpose: build of the fgc camera-service (C++17, Aravis 0.8, libmosquitto, toml11, nlohmann-json, valijson)
# and its GoogleTest unit tests (run by ctest).
cmake_minimum_required(VERSION 3.16)
project(fgc_camera_service LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

# Warnings are errors: fix them, do not silence them.
set(FGC_WARNINGS -Wall -Wextra -Werror)

# FGC_SANITIZE=address (ASan + UBSan) or thread (TSan, for the worker/network threads): a separate
# build directory whose ctest runs the unit tests under the sanitizer (`make test-cpp` runs both).
set(FGC_SANITIZE "" CACHE STRING "'' | address | thread")
if(FGC_SANITIZE STREQUAL "address")
  set(FGC_SANITIZER_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  set(FGC_SANITIZER_ENV "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1;UBSAN_OPTIONS=print_stacktrace=1")
elseif(FGC_SANITIZE STREQUAL "thread")
  set(FGC_SANITIZER_FLAGS -fsanitize=thread -fno-omit-frame-pointer)
  set(FGC_SANITIZER_ENV "TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1")
elseif(NOT FGC_SANITIZE STREQUAL "")
  message(FATAL_ERROR "FGC_SANITIZE must be '', 'address' or 'thread', not '${FGC_SANITIZE}'")
endif()
if(FGC_SANITIZER_FLAGS)
  add_compile_options(${FGC_SANITIZER_FLAGS})
  add_link_options(${FGC_SANITIZER_FLAGS})
endif()

# Hardening of the release builds (Release, RelWithDebInfo: what make build, systemd and the image run):
# fortified libc calls (needs -O1 or more, so not in Debug), stack canaries, a read-only GOT bound at start
# (full RELRO), a position-independent executable (ASLR for the binary itself). The sanitizer builds keep
# their own instrumentation instead (FORTIFY and ASan intercept the same calls).
# tests/camera_service/test_hardening.py checks the built binary with readelf.
include(CheckPIESupported)
check_pie_supported()
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(FGC_SANITIZE STREQUAL "" AND CMAKE_BUILD_TYPE MATCHES "^(Release|RelWithDebInfo|MinSizeRel)$")
  # -U first: a toolchain that defines _FORTIFY_SOURCE already (Ubuntu's) would warn of a redefinition
  add_compile_options(-U_FORTIFY_SOURCE -D_FORTIFY_SOURCE=2 -fstack-protector-strong)
  add_link_options(-Wl,-z,relro,-z,now)
endif()

find_package(PkgConfig REQUIRED)
# aravis-0.8.pc lists libusb-1.0 as a private requirement that Debian's libaravis-dev does not pull in;
# so take glib from pkg-config and Aravis' header and library directly (no extra -dev package needed).
pkg_check_modules(GLIB REQUIRED IMPORTED_TARGET glib-2.0 gobject-2.0 gio-2.0)
find_path(ARAVIS_INCLUDE_DIR arv.h PATH_SUFFIXES aravis-0.8 REQUIRED)
find_library(ARAVIS_LIBRARY NAMES aravis-0.8 REQUIRED)
add_library(fgc_aravis INTERFACE)
target_include_directories(fgc_aravis INTERFACE ${ARAVIS_INCLUDE_DIR})
target_link_libraries(fgc_aravis INTERFACE ${ARAVIS_LIBRARY} PkgConfig::GLIB)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)  # sd_notify
find_package(nlohmann_json 3.10 REQUIRED)
find_package(toml11 REQUIRED)
find_package(Threads REQUIRED)
find_path(VALIJSON_INCLUDE_DIR valijson/validator.hpp REQUIRED)
find_package(GTest REQUIRED)

add_library(fgc_camera_core STATIC
  src/log.cpp
  src/labels.cpp
  src/config.cpp
  src/spool.cpp
  src/rotate.cpp
  src/events.cpp
  src/schema_registry.cpp
  src/inbound.cpp
  src/settings.cpp
  src/trigger.cpp
  src/camera_worker.cpp
  src/aravis_device.cpp
  src/bus.cpp
  src/service.cpp
  src/liveness.cpp
  src/config_schema.cpp
)
target_include_directories(fgc_camera_core PUBLIC src ${VALIJSON_INCLUDE_DIR})
target_compile_definitions(fgc_camera_core PUBLIC _GNU_SOURCE)
target_compile_options(fgc_camera_core PRIVATE ${FGC_WARNINGS})
target_link_libraries(fgc_camera_core PUBLIC fgc_aravis PkgConfig::MOSQUITTO PkgConfig::SYSTEMD nlohmann_json::nlohmann_json
                      toml11::toml11 Threads::Threads)

add_executable(fgc-camera-service src/main.cpp)
target_link_libraries(fgc-camera-service PRIVATE fgc_camera_core)
target_compile_options(fgc-camera-service PRIVATE ${FGC_WARNINGS})

enable_testing()
add_executable(fgc-camera-service-tests
  tests/test_config.cpp
  tests/test_labels.cpp
  tests/test_spool.cpp
  tests/test_rotate.cpp
  tests/test_events.cpp
  tests/test_inbound.cpp
  tests/test_settings.cpp
  tests/test_trigger.cpp
  tests/test_worker.cpp
  tests/test_log.cpp
  tests/test_inbound_fuzz.cpp
  tests/test_config_schema.cpp
  tests/test_bus_queue.cpp
)
target_link_libraries(fgc-camera-service-tests PRIVATE fgc_camera_core GTest::gtest GTest::gtest_main)
target_compile_options(fgc-camera-service-tests PRIVATE ${FGC_WARNINGS})
# Assets and the repository's real schema files, found from the source tree (works from a clean clone).
get_filename_component(FGC_REPO_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
target_compile_definitions(fgc-camera-service-tests PRIVATE
  FGC_TEST_ASSETS="${CMAKE_CURRENT_SOURCE_DIR}/tests/assets"
  FGC_SCHEMA_DIR="${FGC_REPO_ROOT}/schemas")
include(GoogleTest)
gtest_discover_tests(fgc-camera-service-tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120
                     ENVIRONMENT "${FGC_SANITIZER_ENV}")
