"""The robot contract (docs/CONTRACT.md): the robot description and its URDF, the actuator
models, the parameter-file format and where the package's shared files are (pure)."""
