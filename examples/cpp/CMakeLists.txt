# radet_detect: runs an AOTInductor package written by `python -m radet.export format=aoti` with no Python.
# Build against the libtorch that ships in the torch wheel (the package's compiled code was made for it):
#   cmake -S examples/cpp -B build/cpp -DCMAKE_PREFIX_PATH="$(python -c 'import torch.utils; print(torch.utils.cmake_prefix_path)')"
#   cmake --build build/cpp
cmake_minimum_required(VERSION 3.18)
project(radet_detect LANGUAGES CXX)

find_package(Torch REQUIRED)

add_executable(radet_detect radet_detect.cpp)
target_compile_features(radet_detect PRIVATE cxx_std_17)
target_compile_options(radet_detect PRIVATE ${TORCH_CXX_FLAGS})
target_link_libraries(radet_detect PRIVATE ${TORCH_LIBRARIES} ${CMAKE_DL_LIBS})
# Find libtorch at run time where it was found at build time (the wheel's lib folder), without LD_LIBRARY_PATH.
set_target_properties(radet_detect PROPERTIES BUILD_RPATH "${TORCH_INSTALL_PREFIX}/lib")
