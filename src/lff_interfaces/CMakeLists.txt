cmake_minimum_required(VERSION 3.20)
project(lff_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

# PyPI ROS wheels: their exported `<pkg>::<pkg>__rosidl_generator_py` targets carry the include dirs of the
# machine that built them (/opt/python/cp311-cp311/...), and CMake refuses non-existent include dirs at
# generate time. Point such targets at this machine's Python and NumPy headers. Only targets with a
# missing include dir are touched, so on a system Jazzy (all paths exist) this does nothing.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)

function(lff_fix_rosidl_generator_py_includes)
  get_directory_property(_imported IMPORTED_TARGETS)
  foreach(_target IN LISTS _imported)
    if(NOT _target MATCHES "__rosidl_generator_py$")
      continue()
    endif()
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_missing FALSE)
    foreach(_dir IN LISTS _dirs)
      if(NOT _dir MATCHES "^\\$<" AND NOT IS_DIRECTORY "${_dir}")
        set(_missing TRUE)
      endif()
    endforeach()
    if(_missing)
      message(STATUS "lff_interfaces: ${_target}: include dirs '${_dirs}' do not exist here, "
        "using ${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
      set_target_properties(${_target} PROPERTIES
        INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
    endif()
  endforeach()
endfunction()

# Now for the targets already imported, and once more at the end of this directory for the ones that
# rosidl_generate_interfaces imports itself.
lff_fix_rosidl_generator_py_includes()
cmake_language(DEFER CALL lff_fix_rosidl_generator_py_includes)

file(GLOB _msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
list(SORT _msg_files)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msg_files}
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
