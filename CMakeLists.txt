# vgr: Video Gaussian Representation on any OpenCL device. Top-level build: library `vgr`, CLI `vgr`,
# doctest suite `vgr_tests` (run by ctest). Dependencies are Debian 12 packages (scripts/install-deps.sh).
cmake_minimum_required(VERSION 3.25)
project(vgr VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(VGR_BUILD_TESTS "Build the doctest suite" ON)
option(VGR_SANITIZE "Build with address and undefined-behaviour sanitizers" OFF)
option(VGR_FUZZ "Build the libFuzzer targets of the file readers (clang; tests/fuzz, scripts/fuzz.sh)" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

add_compile_definitions(CL_TARGET_OPENCL_VERSION=300)
find_package(Threads REQUIRED)
find_package(OpenCL REQUIRED)
find_package(CLBlast REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(ZLIB REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio video optflow)
# Debian 12's OpenImageIO CMake config insists on the command-line tools being installed; its
# pkg-config file does not.
find_package(PkgConfig REQUIRED)
pkg_check_modules(OIIO REQUIRED IMPORTED_TARGET OpenImageIO)

if(VGR_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# --- kernels embedded into the binary --------------------------------------------------------------
file(GLOB_RECURSE VGR_KERNEL_FILES CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/kernels/*.cl" "${CMAKE_SOURCE_DIR}/kernels/*.h")
set(VGR_EMBEDDED "${CMAKE_BINARY_DIR}/generated/embedded_kernels.cpp")
add_custom_command(
  OUTPUT "${VGR_EMBEDDED}"
  COMMAND ${CMAKE_COMMAND} -DKERNEL_DIR=${CMAKE_SOURCE_DIR}/kernels -DOUTPUT=${VGR_EMBEDDED}
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_kernels.cmake
  DEPENDS ${VGR_KERNEL_FILES} ${CMAKE_SOURCE_DIR}/cmake/embed_kernels.cmake
  COMMENT "Embedding OpenCL kernels")

# --- library -------------------------------------------------------------------------------------
file(GLOB VGR_HOST_SOURCES CONFIGURE_DEPENDS host/*.cpp)
file(GLOB_RECURSE VGR_SRC_SOURCES CONFIGURE_DEPENDS src/*.cpp)
# The command line's own files stay out; its text parsers (app/cli_util) are library code the serving
# commands' library halves use too.
list(FILTER VGR_SRC_SOURCES EXCLUDE REGEX "/src/app/(cmd_|main)[^/]*$")
add_library(vgr STATIC ${VGR_HOST_SOURCES} ${VGR_SRC_SOURCES} ${VGR_EMBEDDED})
target_include_directories(vgr PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(vgr PUBLIC OpenCL::OpenCL clblast Eigen3::Eigen nlohmann_json::nlohmann_json ${OpenCV_LIBS} PkgConfig::OIIO ZLIB::ZLIB Threads::Threads)
target_compile_options(vgr PRIVATE -Wall -Wextra)

# --- command-line tool -------------------------------------------------------------------------------
file(GLOB VGR_APP_SOURCES CONFIGURE_DEPENDS src/app/cmd_*.cpp src/app/main.cpp)
add_executable(vgr_cli ${VGR_APP_SOURCES})
set_target_properties(vgr_cli PROPERTIES OUTPUT_NAME vgr)
target_link_libraries(vgr_cli PRIVATE vgr CLI11::CLI11)
target_compile_options(vgr_cli PRIVATE -Wall -Wextra)
install(TARGETS vgr_cli RUNTIME DESTINATION bin)

# --- tests ---------------------------------------------------------------------------------------
if(VGR_BUILD_TESTS)
  enable_testing()
  find_package(doctest REQUIRED)
  include(doctest)
  file(GLOB VGR_TEST_SOURCES CONFIGURE_DEPENDS tests/*.cpp)
  add_executable(vgr_tests ${VGR_TEST_SOURCES})
  target_link_libraries(vgr_tests PRIVATE vgr doctest::doctest)
  target_compile_definitions(vgr_tests PRIVATE VGR_CLI_PATH="$<TARGET_FILE:vgr_cli>" VGR_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_dependencies(vgr_tests vgr_cli)
  # Every device test runs on every device; rusticl's CPU device is enabled for the tests, and the
  # program cache lives in the build tree so runs do not touch the user's cache.
  doctest_discover_tests(vgr_tests
    PROPERTIES ENVIRONMENT "RUSTICL_ENABLE=llvmpipe;VGR_CACHE_DIR=${CMAKE_BINARY_DIR}/kernel-cache"
    ADD_LABELS 0)
endif()

# --- fuzz targets (clang only; docs/reliability.md) ---------------------------------------------------
if(VGR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
