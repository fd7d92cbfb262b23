# Owns: the libFuzzer build (-DVGR_FUZZ=ON, clang only; docs/reliability.md): the file readers and what they
# link against compiled once with coverage, AddressSanitizer and UndefinedBehaviorSanitizer into
# vgr_fuzz_readers, one fuzz_<target> per reader (tests/fuzz/fuzz_<target>.cpp), fuzz_make_corpus (writes
# the seed corpus of tests/fuzz/corpus with the library's own writers), and the `fuzzers` target building
# them all. No device is used: runtime and engine are linked only because model.cpp and checkpoint.cpp
# also hold the device copies and the checkpoint's device half.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "VGR_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(VGR_FUZZ_SAN -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
# The readers under test and the closure of what their objects reference.
set(VGR_FUZZ_SOURCES
  ${CMAKE_SOURCE_DIR}/src/io/npy.cpp ${CMAKE_SOURCE_DIR}/src/io/npz.cpp ${CMAKE_SOURCE_DIR}/src/io/checksum.cpp
  ${CMAKE_SOURCE_DIR}/src/io/json_fields.cpp
  ${CMAKE_SOURCE_DIR}/src/io/atomic_file.cpp ${CMAKE_SOURCE_DIR}/src/io/image_io.cpp
  ${CMAKE_SOURCE_DIR}/src/model/model.cpp
  ${CMAKE_SOURCE_DIR}/src/train/scene.cpp ${CMAKE_SOURCE_DIR}/src/train/occlusion_depth.cpp ${CMAKE_SOURCE_DIR}/src/train/checkpoint.cpp
  ${CMAKE_SOURCE_DIR}/src/train/config.cpp ${CMAKE_SOURCE_DIR}/src/train/arap_term.cpp
  ${CMAKE_SOURCE_DIR}/src/splat/engine.cpp ${CMAKE_SOURCE_DIR}/src/primitives/device_sort.cpp
  ${CMAKE_SOURCE_DIR}/host/runtime.cpp ${CMAKE_SOURCE_DIR}/host/device.cpp ${CMAKE_SOURCE_DIR}/host/errors.cpp
  ${CMAKE_SOURCE_DIR}/host/kernel_sources.cpp ${VGR_EMBEDDED})
add_library(vgr_fuzz_readers STATIC ${VGR_FUZZ_SOURCES})
target_include_directories(vgr_fuzz_readers PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(vgr_fuzz_readers PUBLIC OpenCL::OpenCL Eigen3::Eigen nlohmann_json::nlohmann_json
                      ${OpenCV_LIBS} PkgConfig::OIIO ZLIB::ZLIB)
target_compile_options(vgr_fuzz_readers PUBLIC ${VGR_FUZZ_SAN} PRIVATE -fsanitize=fuzzer-no-link)
target_link_options(vgr_fuzz_readers PUBLIC -fsanitize=address,undefined)

add_custom_target(fuzzers)
foreach(target npy npz model checkpoint scene)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_link_libraries(fuzz_${target} PRIVATE vgr_fuzz_readers)
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer -Wall -Wextra)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  add_dependencies(fuzzers fuzz_${target})
endforeach()
add_executable(fuzz_make_corpus fuzz_make_corpus.cpp)
target_link_libraries(fuzz_make_corpus PRIVATE vgr_fuzz_readers)
add_dependencies(fuzzers fuzz_make_corpus)
