"""Write a tiny ONNX model by hand, in protobuf wire format: no ``onnx`` package needed.

``torch.onnx.export`` needs the ``onnx`` package, which this machine lacks, so the detector
test builds its model directly. Field numbers follow onnx/onnx.proto: ModelProto (ir_version
1, producer_name 2, graph 7, opset_import 8), GraphProto (node 1, name 2, initializer 5,
input 11, output 12), NodeProto (input 1, output 2, op_type 4, attribute 5), TensorProto
(dims 1, data_type 2, name 8, raw_data 9), AttributeProto (name 1, i 3, ints 8, type 20),
ValueInfoProto (name 1, type 2 -> TypeProto.tensor_type 1 -> elem_type 1, shape 2).
"""
import numpy as np


def _varint(n):
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if not n:
            out.append(b)
            return bytes(out)
        out.append(b | 0x80)

def _key(field, wt): return _varint((field << 3) | wt)
def f_varint(field, n): return _key(field, 0) + _varint(n)
def f_bytes(field, b): return _key(field, 2) + _varint(len(b)) + b
def f_str(field, s): return f_bytes(field, s.encode())

def tensor(name, arr):
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    out = b"".join(f_varint(1, d) for d in arr.shape)
    out += f_varint(2, 1)  # FLOAT
    out += f_str(8, name)
    out += f_bytes(9, arr.tobytes())
    return out

def value_info(name, shape):
    dims = b"".join(f_bytes(1, f_varint(1, d)) for d in shape)
    ttype = f_varint(1, 1) + f_bytes(2, dims)
    return f_str(1, name) + f_bytes(2, f_bytes(1, ttype))

def attr_ints(name, ints):
    # AttributeProto: name=1, ints=8, type=20 (INTS=7)
    return f_str(1, name) + b"".join(f_varint(8, i) for i in ints) + f_varint(20, 7)

def attr_int(name, i):
    return f_str(1, name) + f_varint(3, i) + f_varint(20, 2)

def node(op, inputs, outputs, attrs=()):
    out = b"".join(f_str(1, i) for i in inputs) + b"".join(f_str(2, o) for o in outputs)
    out += f_str(4, op)
    out += b"".join(f_bytes(5, a) for a in attrs)
    return out

def model(nodes, inits, inputs, outputs, opset=13):
    g = b"".join(f_bytes(1, n) for n in nodes) + f_str(2, "g")
    g += b"".join(f_bytes(5, t) for t in inits)
    g += b"".join(f_bytes(11, v) for v in inputs) + b"".join(f_bytes(12, v) for v in outputs)
    opset_b = f_str(1, "") + f_varint(2, opset)
    return f_varint(1, 7) + f_str(2, "dgmem-test") + f_bytes(7, g) + f_bytes(8, opset_b)

def tensor_i64(name, arr):
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    out = b"".join(f_varint(1, d) for d in arr.shape)
    out += f_varint(2, 7)  # INT64
    out += f_str(8, name)
    out += f_bytes(9, arr.tobytes())
    return out
