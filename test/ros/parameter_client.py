"""Read a node's parameters over DDS, through its ~/get_parameters and ~/describe_parameters."""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters

#: ParameterType -> (name, the ParameterValue field holding the value).
_FIELDS = {
    ParameterType.PARAMETER_BOOL: ('bool', 'bool_value'),
    ParameterType.PARAMETER_INTEGER: ('integer', 'integer_value'),
    ParameterType.PARAMETER_DOUBLE: ('double', 'double_value'),
    ParameterType.PARAMETER_STRING: ('string', 'string_value'),
    ParameterType.PARAMETER_INTEGER_ARRAY: ('integer array', 'integer_array_value'),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ('double array', 'double_array_value'),
}


def typed_value(value: ParameterValue) -> tuple[str, Any]:
    """Return (type name, value) of a ParameterValue; arrays as lists."""
    name, field = _FIELDS.get(value.type, ('not set', ''))
    out = getattr(value, field) if field else None
    return name, list(out) if 'array' in name else out


def get_parameters(client: Any, node: str, names: list[str],
                   timeout: float = 20.0) -> dict[str, tuple[str, Any]]:
    """Return name -> (type name, value) of parameters of a node (its full name, '/ns/name')."""
    service = client.node.create_client(GetParameters, f'{node}/get_parameters')
    try:
        response = client.call(service, GetParameters.Request(names=names), timeout)
    finally:
        client.node.destroy_client(service)
    return {n: typed_value(v) for n, v in zip(names, response.values)}


def describe_parameters(client: Any, node: str, names: list[str],
                        timeout: float = 20.0) -> dict[str, ParameterDescriptor]:
    """Return name -> ParameterDescriptor of parameters of a node."""
    service = client.node.create_client(DescribeParameters, f'{node}/describe_parameters')
    try:
        response = client.call(service, DescribeParameters.Request(names=names), timeout)
    finally:
        client.node.destroy_client(service)
    return dict(zip(names, response.descriptors))
