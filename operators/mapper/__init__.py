"""Language-embedded Gaussian splatting mapper with submaps (see ``operators.mapper.mapping``).

``operators.mapper:Mapper`` (= ``operators.mapper.operator:Mapper``) is the operator."""


def __getattr__(name: str):
    # lazy, so that importing the algorithm core does not pull in the runtime
    if name == "Mapper":
        from .operator import Mapper
        return Mapper
    raise AttributeError(name)
