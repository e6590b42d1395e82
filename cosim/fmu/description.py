"""The two model descriptions (FMI 2.0 and FMI 3.0) and the FMI 3 variable table, from one variable list.

FMI 3 value references are unique across types and may name arrays: consecutive scalars ``name[1..n]`` of
one FMI 2 type (the rotor commands ``f_cmd``) become one FMI 3 array variable ``name`` with a ``Dimension``.
Every other variable keeps its FMI 2 name, so both FMUs read alike.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from cosim.fmu.units import unit_definitions_xml
from cosim.fmu.variables import VARIABLES, Variable

MODEL_IDENTIFIER = "Multirotor"
DESCRIPTION = ("Multirotor (any rotor layout up to 8, tilted rotors) with proximity aerodynamics: ground, ceiling"
               " and wall effects, confined-space turbulence, drag/wind, rotor faults; generated from CasADi by"
               " cosim. Defaults: the Fiberthex hexarotor hovering 1 m over an open floor, effects off.")
ARRAY_INPUTS = ("f_cmd",)  # FMI 3 arrays (FMI 2 names them f_cmd[1]..f_cmd[8])
KIND = {"Real": 0, "Integer": 1, "Boolean": 2}
FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
DEFAULT_EXPERIMENT = '  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.004"/>'


@dataclass(frozen=True)
class Fmi3Variable:
    name: str
    vr: int
    members: tuple[Variable, ...]  # the FMI 2 scalars it holds, consecutive FMI 2 value references

    @property
    def first(self) -> Variable:
        return self.members[0]


TIME_VR = 0  # FMI 3's one independent variable; the model's variables follow from 1
KIND_TIME = 3


def fmi3_variables() -> list[Fmi3Variable]:
    out: list[Fmi3Variable] = []
    first_vr = TIME_VR + 1
    k = 0
    while k < len(VARIABLES):
        v = VARIABLES[k]
        m = re.fullmatch(r"(.+)\[1\]", v.name)
        if m and m.group(1) in ARRAY_INPUTS:
            members = [w for w in VARIABLES if re.fullmatch(re.escape(m.group(1)) + r"\[\d+\]", w.name)]
            assert [w.vr for w in members] == list(range(v.vr, v.vr + len(members)))
            out.append(Fmi3Variable(m.group(1), first_vr + len(out), tuple(members)))
            k += len(members)
        else:
            out.append(Fmi3Variable(v.name, first_vr + len(out), (v,)))
            k += 1
    return out


FMI3_VARIABLES = fmi3_variables()


def _fmt(x: float) -> str:
    return repr(float(x))


def _start(v: Variable) -> str:
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Integer":
        return str(int(v.start or 0))
    return _fmt(v.start or 0.0)


def _real_attrs(v: Variable) -> str:
    attrs = f" unit={quoteattr(v.unit)}" if v.unit else ""
    return attrs + _bounds(v)


def _bounds(v: Variable) -> str:
    low, high = v.bounds
    fmt = (lambda x: str(int(x))) if v.type == "Integer" else _fmt
    return (f' min="{fmt(low)}"' if low is not None else "") + (f' max="{fmt(high)}"' if high is not None else "")


def _units() -> list[str]:
    return unit_definitions_xml({v.unit for v in VARIABLES if v.type == "Real"})


def fmi2_description(guid: str, source_files: list[str]) -> str:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_IDENTIFIER}" guid="{guid}"',
        f"  description={quoteattr(DESCRIPTION)}",
        '  generationTool="cosim" variableNamingConvention="structured" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
        "    <SourceFiles>", *[f'      <File name="{f}"/>' for f in source_files], "    </SourceFiles>",
        "  </CoSimulation>", *_units(), DEFAULT_EXPERIMENT, "  <ModelVariables>",
    ]
    outputs: list[int] = []
    for index, v in enumerate(VARIABLES, start=1):
        attrs = (f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}"'
                 f' variability="{v.variability}" description={quoteattr(v.description)}')
        if v.causality == "output":
            outputs.append(index)
            attrs += ' initial="calculated"'
        type_attrs = "" if v.start is None else f' start="{_start(v)}"'
        if v.type == "Real":
            type_attrs += _real_attrs(v)
        elif v.type == "Integer":
            type_attrs += _bounds(v)
        lines.append(f"    <ScalarVariable {attrs}><{v.type}{type_attrs}/></ScalarVariable>")
    lines += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    lines += [f'      <Unknown index="{i}"/>' for i in outputs]
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    lines += [f'      <Unknown index="{i}"/>' for i in outputs]
    lines += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def _fmi3_variable(var: Fmi3Variable) -> str:
    v = var.first
    attrs = (f'name={quoteattr(var.name)} valueReference="{var.vr}" causality="{v.causality}"'
             f' variability="{v.variability}"')
    description = v.description if len(var.members) == 1 else re.sub(r"rotor \d+", "each rotor", v.description)
    attrs += f" description={quoteattr(description)}"
    if v.start is not None:
        attrs += f' start="{" ".join(_start(w) for w in var.members)}"'
    if v.type == "Real":
        attrs += _real_attrs(v)
    elif v.type == "Integer":
        attrs += _bounds(v)
    tag = FMI3_TYPE[v.type]
    if len(var.members) == 1:
        return f"    <{tag} {attrs}/>"
    return f'    <{tag} {attrs}><Dimension start="{len(var.members)}"/></{tag}>'


def fmi3_description(guid: str) -> str:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="3.0" modelName="{MODEL_IDENTIFIER}" instantiationToken="{guid}"',
        f'  description={quoteattr(DESCRIPTION)} generationTool="cosim" variableNamingConvention="structured">',
        f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUState="false" canSerializeFMUState="false" providesDirectionalDerivatives="false"'
        ' providesAdjointDerivatives="false" providesIntermediateUpdate="false" hasEventMode="false"/>',
        *_units(), DEFAULT_EXPERIMENT, "  <ModelVariables>",
        f'    <Float64 name="time" valueReference="{TIME_VR}" causality="independent" variability="continuous"'
        ' description="simulation time" unit="s"/>',
        *[_fmi3_variable(var) for var in FMI3_VARIABLES],
        "  </ModelVariables>", "  <ModelStructure>",
    ]
    outputs = [var.vr for var in FMI3_VARIABLES if var.first.causality == "output"]
    lines += [f'    <Output valueReference="{vr}"/>' for vr in outputs]
    lines += [f'    <InitialUnknown valueReference="{vr}"/>' for vr in outputs]
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def fmi3_build_description(source_files: list[str]) -> str:
    """``sources/buildDescription.xml``: how to compile the FMI 3 binary from the shipped sources."""
    files = "\n".join(f'        <SourceFile name="{f}"/>' for f in source_files)
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>', '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier="{MODEL_IDENTIFIER}">', '    <SourceFileSet language="C99">',
        files, "    </SourceFileSet>", "  </BuildConfiguration>", "</fmiBuildDescription>", ""])


def fmi3_tables() -> dict[str, list[str]]:
    """C tables of the FMI 3 layer: per FMI 3 value reference its kind, first core vr and length."""
    assert [var.vr for var in FMI3_VARIABLES] == list(range(TIME_VR + 1, TIME_VR + 1 + len(FMI3_VARIABLES)))
    return {
        "mr3_kind": [str(KIND_TIME)] + [str(KIND[var.first.type]) for var in FMI3_VARIABLES],
        "mr3_first": ["0"] + [str(var.first.vr) for var in FMI3_VARIABLES],
        "mr3_length": ["1"] + [str(len(var.members)) for var in FMI3_VARIABLES],
    }
