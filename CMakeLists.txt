cmake_minimum_required(VERSION 3.25)
project(rinknav VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(RINKNAV_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(RINKNAV_TESTS "Build the tests" ON)
option(RINKNAV_SANITIZE "Build everything with ASan and UBSan, both fatal (the sanitized ctest run)" OFF)

find_package(Boost 1.74 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(spdlog 1.10 REQUIRED)
find_package(Threads REQUIRED)
# libmosquitto (Debian libmosquitto-dev): the optional MQTT output, and its test's subscriber.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET GLOBAL libmosquitto)

add_compile_options(-Wall -Wextra -Wpedantic)
if(CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  # Boost 1.74 only enables coroutines for clang via <experimental/coroutine> (STYLE.md §7, pitfall 2).
  add_compile_definitions(BOOST_ASIO_HAS_CO_AWAIT=1 BOOST_ASIO_HAS_STD_COROUTINE=1)
endif()

add_compile_definitions(RINKNAV_VERSION="${PROJECT_VERSION}")

if(RINKNAV_FUZZ)
  # Fuzz build: the pure codecs, the config loader and the static path resolver, instrumented;
  # nothing with Asio/Beast (slow under ASan). UBSan is fatal, so a finding stops the run.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
  add_subdirectory(protocol)
  add_subdirectory(config)
  add_subdirectory(tests/fuzz)
  return()
endif()

if(RINKNAV_SANITIZE)
  # Every program and test, so that the daemon the loopback tests start is checked too.
  add_compile_options(-O1 -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

add_subdirectory(protocol)
add_subdirectory(config)
add_subdirectory(server)
add_subdirectory(clients)

if(RINKNAV_TESTS)
  include(CTest)
  add_subdirectory(tests)
endif()
