"""KR 6-2 robot description: the parameter file, its loader, the DH chain and the URDF."""

from kr6_description.model import (ParameterFileError, RobotModel, Tool, default_model,
                                   default_parameter_file, load_model, model_from_dict)

__all__ = ["ParameterFileError", "RobotModel", "Tool", "default_model",
           "default_parameter_file", "load_model", "model_from_dict"]
