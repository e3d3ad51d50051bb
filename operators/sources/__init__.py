"""RGB-D sources: dataset folders (``dataset.yaml`` or TUM layout) and live cameras.

``operators.sources:DatasetSource`` (= ``operators.sources.dataset_operator:DatasetSource``),
``operators.sources:CameraSource`` (= ``operators.sources.camera:CameraSource``)."""


def __getattr__(name: str):
    # lazy, so that the dataset reader does not pull in the runtime
    if name == "DatasetSource":
        from .dataset_operator import DatasetSource
        return DatasetSource
    if name == "CameraSource":
        from .camera import CameraSource
        return CameraSource
    raise AttributeError(name)
