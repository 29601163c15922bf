cmake_minimum_required(VERSION 3.18)
project(heightcast_geo LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
find_package(Threads REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# Debian ships FindGeographicLib.cmake here rather than on the default module path.
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib /usr/lib/x86_64-linux-gnu/cmake/GeographicLib)
find_package(GeographicLib REQUIRED)

nanobind_add_module(_geo NB_STATIC ingest/_geo/geo.cpp ingest/_geo/warp.cpp ingest/_geo/usgsdem_fields.cpp ingest/_geo/rtin.cpp)
target_include_directories(_geo PRIVATE ${GeographicLib_INCLUDE_DIRS})
target_link_libraries(_geo PRIVATE ${GeographicLib_LIBRARIES} Threads::Threads)
install(TARGETS _geo LIBRARY DESTINATION ingest)
