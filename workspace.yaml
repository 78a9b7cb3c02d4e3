load_from:
  - python_module:
      module_name: pipelines.definitions
      working_directory: .
      location_name: motion_prototypes
