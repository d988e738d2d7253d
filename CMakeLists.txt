# padpose: one CMakeLists for both drivers.
#  - scikit-build-core (SKBUILD): the core is linked statically into the Python module _core.
#  - plain CMake / Debian: shared libpadpose.so.N, headers, exported padpose::padpose, pkg-config,
#    the standalone test binary, and the Python package installed to PADPOSE_PYTHON_INSTALL_DIR.
cmake_minimum_required(VERSION 3.18)
project(padpose VERSION 0.1.0 LANGUAGES CXX)

set(PADPOSE_SOVERSION 0)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(PADPOSE_BUILD_TESTS "Build the standalone C++ test binary padpose_selftest" ON)
option(PADPOSE_BUILD_PYTHON "Build the Python module padpose._core" ON)
option(PADPOSE_WERROR "Treat compiler warnings as errors" OFF)
option(PADPOSE_ASAN "Build with AddressSanitizer and UBSan" OFF)
option(PADPOSE_FUZZ "Build padpose_fuzz with libFuzzer (clang; with PADPOSE_ASAN); else it is a seeded random driver" OFF)
set(PADPOSE_PYTHON_INSTALL_DIR "lib/python3/dist-packages" CACHE STRING
    "Where the plain CMake build installs the Python package (relative to the prefix)")

include(GNUInstallDirs)

find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc calib3d imgcodecs videoio features2d aruco)
# AprilTag pads decode through Debian's libapriltag (libapriltag-dev); without it they are refused.
find_path(APRILTAG_INCLUDE_DIR apriltag/apriltag.h)
find_library(APRILTAG_LIBRARY apriltag)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

function(padpose_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local>
                         -Wno-deprecated-enum-enum-conversion)
  if(PADPOSE_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(PADPOSE_ASAN)
    # Every UBSan finding stops the run (a report that only scrolls by is no test).
    target_compile_options(${target} PRIVATE -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endif()
endfunction()

file(GLOB PADPOSE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp)
set(PADPOSE_OPENCV_LIBS opencv_core opencv_imgproc opencv_calib3d opencv_imgcodecs opencv_videoio opencv_features2d
    opencv_aruco)

if(SKBUILD)
  add_library(padpose STATIC ${PADPOSE_SOURCES})
else()
  add_library(padpose SHARED ${PADPOSE_SOURCES})
  set_target_properties(padpose PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PADPOSE_SOVERSION})
endif()
add_library(padpose::padpose ALIAS padpose)
target_include_directories(padpose PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(padpose PUBLIC ${PADPOSE_OPENCV_LIBS} PRIVATE Eigen3::Eigen)
if(APRILTAG_INCLUDE_DIR AND APRILTAG_LIBRARY)
  message(STATUS "padpose: AprilTag pads through ${APRILTAG_LIBRARY}")
  target_include_directories(padpose SYSTEM PRIVATE ${APRILTAG_INCLUDE_DIR})
  target_link_libraries(padpose PRIVATE ${APRILTAG_LIBRARY})
  target_compile_definitions(padpose PRIVATE PADPOSE_HAVE_APRILTAG)
else()
  message(STATUS "padpose: libapriltag not found; AprilTag pads are refused")
endif()
target_compile_definitions(padpose PRIVATE PADPOSE_VERSION_STRING="${PROJECT_VERSION}")
padpose_set_warnings(padpose)
if(PADPOSE_FUZZ)
  target_compile_options(padpose PRIVATE -fsanitize=fuzzer-no-link)  # the core's coverage guides libFuzzer
endif()

# ---------------------------------------------------------------- Python module
if(PADPOSE_BUILD_PYTHON OR SKBUILD)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 2.10 CONFIG REQUIRED)
  file(GLOB PADPOSE_BINDINGS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/bindings/*.cpp)
  pybind11_add_module(_core MODULE ${PADPOSE_BINDINGS})
  target_link_libraries(_core PRIVATE padpose Eigen3::Eigen)
  padpose_set_warnings(_core)
  if(SKBUILD)
    install(TARGETS _core LIBRARY DESTINATION padpose)
  else()
    # A runnable package in the build tree: the sources linked beside the module, for ctest/pytest.
    set(PADPOSE_PY_BUILD_DIR ${CMAKE_BINARY_DIR}/python/padpose)
    set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${PADPOSE_PY_BUILD_DIR}
                                           BUILD_RPATH "$<TARGET_FILE_DIR:padpose>")
    file(GLOB_RECURSE PADPOSE_PY_FILES RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/python/padpose
         CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/padpose/*)
    foreach(f ${PADPOSE_PY_FILES})
      if(NOT f MATCHES "__pycache__")
        configure_file(${CMAKE_CURRENT_SOURCE_DIR}/python/padpose/${f} ${PADPOSE_PY_BUILD_DIR}/${f} COPYONLY)
      endif()
    endforeach()
    install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/python/padpose
            DESTINATION ${PADPOSE_PYTHON_INSTALL_DIR}
            PATTERN "__pycache__" EXCLUDE PATTERN "*.pyc" EXCLUDE)
    install(TARGETS _core LIBRARY DESTINATION ${PADPOSE_PYTHON_INSTALL_DIR}/padpose)
  endif()
endif()

# ---------------------------------------------------------------- install (plain CMake / Debian)
if(NOT SKBUILD)
  include(CMakePackageConfigHelpers)
  install(TARGETS padpose EXPORT padposeTargets
          LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
          INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(DIRECTORY cpp/include/padpose DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(EXPORT padposeTargets NAMESPACE padpose:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/padpose)
  configure_package_config_file(cpp/padposeConfig.cmake.in ${CMAKE_BINARY_DIR}/padposeConfig.cmake
                                INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/padpose)
  write_basic_package_version_file(${CMAKE_BINARY_DIR}/padposeConfigVersion.cmake
                                   COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_BINARY_DIR}/padposeConfig.cmake ${CMAKE_BINARY_DIR}/padposeConfigVersion.cmake
          DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/padpose)
  configure_file(cpp/padpose.pc.in ${CMAKE_BINARY_DIR}/padpose.pc @ONLY)
  install(FILES ${CMAKE_BINARY_DIR}/padpose.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
endif()

# ---------------------------------------------------------------- tests
if(PADPOSE_BUILD_TESTS AND NOT SKBUILD)
  enable_testing()
  file(GLOB PADPOSE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/*.cpp)
  add_executable(padpose_selftest ${PADPOSE_TEST_SOURCES})
  target_link_libraries(padpose_selftest PRIVATE padpose Eigen3::Eigen)
  # The steps the selftest calls one by one (cpp/src/*.hpp, padpose::detail) are internal headers.
  target_include_directories(padpose_selftest PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src)
  padpose_set_warnings(padpose_selftest)
  install(TARGETS padpose_selftest RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  # The fuzz target (cpp/fuzz/fuzz_core.cpp): libFuzzer with PADPOSE_FUZZ, else its seeded random driver;
  # CTest runs it over the committed corpus and 2000 more inputs (tools/sanitize.sh: minutes under ASan + UBSan).
  add_executable(padpose_fuzz ${CMAKE_CURRENT_SOURCE_DIR}/cpp/fuzz/fuzz_core.cpp)
  target_link_libraries(padpose_fuzz PRIVATE padpose Eigen3::Eigen)
  padpose_set_warnings(padpose_fuzz)
  if(PADPOSE_FUZZ)
    target_compile_options(padpose_fuzz PRIVATE -fsanitize=fuzzer)
    target_link_options(padpose_fuzz PRIVATE -fsanitize=fuzzer)
  else()
    target_compile_definitions(padpose_fuzz PRIVATE PADPOSE_FUZZ_DRIVER)
  endif()
  # One CTest test per concept: cpp/tests/test_<concept>.cpp holds TEST_CASE("<concept>/...").
  foreach(src ${PADPOSE_TEST_SOURCES})
    get_filename_component(stem ${src} NAME_WE)
    if(stem MATCHES "^test_(.+)$")
      add_test(NAME selftest_${CMAKE_MATCH_1} COMMAND padpose_selftest --filter ${CMAKE_MATCH_1}/ --require-some)
    endif()
  endforeach()
  # The fuzz corpus: the hand-made seeds (cpp/fuzz/corpus, tools/make_fuzz_seeds.py) and the inputs libFuzzer found
  # and kept (cpp/fuzz/found.tar.gz, unpacked here). libFuzzer writes new finds into its first folder: the build's.
  file(ARCHIVE_EXTRACT INPUT ${CMAKE_CURRENT_SOURCE_DIR}/cpp/fuzz/found.tar.gz DESTINATION ${CMAKE_BINARY_DIR}/fuzz-found)
  add_test(NAME fuzz_corpus COMMAND padpose_fuzz -runs=2000 -seed=1 -timeout=10 ${CMAKE_BINARY_DIR}/fuzz-found
                                    ${CMAKE_CURRENT_SOURCE_DIR}/cpp/fuzz/corpus)
  if(PADPOSE_BUILD_PYTHON)
    add_test(NAME pytest
             COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests
             WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
    set_tests_properties(pytest PROPERTIES ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;PADPOSE_BUILD_DIR=${CMAKE_BINARY_DIR}"
                                           TIMEOUT 3000)
  endif()
endif()
