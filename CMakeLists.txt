cmake_minimum_required(VERSION 3.18)
project(rgc VERSION 0.1.0 LANGUAGES CXX)

# rgc: C++ core (rgc_core), the Python module rgc._core, and the GoogleTest suite.
# scikit-build-core builds only the Python module (RGC_BUILD_PYTHON); ctest runs against a separate
# build with RGC_BUILD_TESTS=ON (see scripts/test.sh and docs/developing.md).
option(RGC_BUILD_TESTS "Build the GoogleTest suite (ctest)" OFF)
option(RGC_BUILD_PYTHON "Build the pybind11 module rgc._core" ${SKBUILD})

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(orocos_kdl REQUIRED)
find_package(urdfdom REQUIRED)
find_package(Threads REQUIRED)

# Warnings for our own code only (third-party headers are included as SYSTEM).
add_library(rgc_warnings INTERFACE)
target_compile_options(rgc_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                              -Wold-style-cast -Wcast-align -Wunused -Woverloaded-virtual
                                              -Wconversion -Wno-sign-conversion)

file(GLOB_RECURSE RGC_CORE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/cpp/*.cpp)
add_library(rgc_core STATIC ${RGC_CORE_SOURCES})
add_library(rgc::core ALIAS rgc_core)
target_compile_features(rgc_core PUBLIC cxx_std_17)
set_target_properties(rgc_core PROPERTIES POSITION_INDEPENDENT_CODE ON CXX_EXTENSIONS OFF)
# rgc_core is position-independent for the Python module. With GCC's default semantic interposition
# every call between its own out-of-line functions then goes through the PLT and is never inlined
# (perf of a simulated trial: ReferenceTrajectory::eval_segment@plt, segment_of@plt). Nothing
# interposes rgc's symbols, so the compiler may assume so (Clang does by default). issue 13 item 6.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(rgc_core PRIVATE -fno-semantic-interposition)
endif()
target_include_directories(rgc_core PUBLIC ${PROJECT_SOURCE_DIR}/include PRIVATE ${PROJECT_SOURCE_DIR}/cpp)
target_include_directories(rgc_core SYSTEM PUBLIC ${orocos_kdl_INCLUDE_DIRS} ${urdfdom_INCLUDE_DIRS})
target_link_libraries(rgc_core PUBLIC Eigen3::Eigen ${orocos_kdl_LIBRARIES} ${urdfdom_LIBRARIES} Threads::Threads
                               PRIVATE rgc_warnings)
# The packaged robot models, for C++ tests and examples run from a build tree.
target_compile_definitions(rgc_core PUBLIC RGC_SOURCE_URDF_DIR="${PROJECT_SOURCE_DIR}/urdf")

if(RGC_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB RGC_BINDING_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bindings/*.cpp)
  pybind11_add_module(_core ${RGC_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE rgc::core rgc_warnings)
  # A developer build puts the module under <build>/python/rgc/, which rgc's package __path__
  # picks up (pkgutil.extend_path) when <build>/python follows python/ on PYTHONPATH.
  set_target_properties(_core PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/rgc)
  # The robot models travel with the module: the wheel has them in rgc/urdf/, a build tree in
  # <build>/python/rgc/urdf/ (found through importlib.resources / the package __path__).
  file(COPY ${PROJECT_SOURCE_DIR}/urdf/ DESTINATION ${CMAKE_BINARY_DIR}/python/rgc/urdf FILES_MATCHING PATTERN "*.urdf")
  # The commit the module was configured from, for provenance (rgc.provenance) where rgc runs from an
  # installed wheel rather than a checkout.
  find_package(Git QUIET)
  set(RGC_GIT_COMMIT "")
  if(GIT_FOUND)
    execute_process(COMMAND ${GIT_EXECUTABLE} describe --always --dirty --abbrev=40 WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                    OUTPUT_VARIABLE RGC_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  endif()
  file(WRITE ${CMAKE_BINARY_DIR}/python/rgc/_build_info.py
       "# Written by CMake when rgc._core was configured (CMakeLists.txt).\ngit_commit = \"${RGC_GIT_COMMIT}\" or None\n")
  if(SKBUILD)
    install(FILES ${CMAKE_BINARY_DIR}/python/rgc/_build_info.py DESTINATION rgc)
    install(TARGETS _core LIBRARY DESTINATION rgc)
    install(DIRECTORY ${PROJECT_SOURCE_DIR}/urdf/ DESTINATION rgc/urdf FILES_MATCHING PATTERN "*.urdf")
  endif()
endif()

if(RGC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()
