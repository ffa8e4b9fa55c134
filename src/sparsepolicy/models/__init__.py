"""Models of the dynamics identified from data: field models (the PDE in its own terms, where
the env has a state) and sensor models (one-step maps of a task's observation)."""

from sparsepolicy.models.field import FieldData, FieldFit, identify_field_model
from sparsepolicy.models.sensor import (
    SensorData,
    SensorFit,
    SensorModel,
    identify_sensor_model,
    shared_windows,
)
from sparsepolicy.models.sensor_task import (
    SensorControl,
    SensorModelEnv,
    SensorModelTask,
    sensor_model_task,
)

__all__ = [
    "FieldData",
    "FieldFit",
    "SensorControl",
    "SensorData",
    "SensorFit",
    "SensorModel",
    "SensorModelEnv",
    "SensorModelTask",
    "identify_field_model",
    "identify_sensor_model",
    "sensor_model_task",
    "shared_windows",
]
