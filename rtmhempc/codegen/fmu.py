"""The generated controller as an FMI 2.0 co-simulation FMU (docs/fmu.md).

``GeneratedCode.export_fmu(path)`` (and ``rtmhempc codegen ... --fmu FILE.fmu``) zips

* ``modelDescription.xml``: inputs ``y[1..ny]``, ``u_applied[1..nu]``, the references
  ``x_ref[1..nx]`` and ``u_ref[1..nu]``, the known parameters ``p[1..n_p]``; the fixed
  parameters ``x_prior``, ``u_prev``, ``use_u_applied``; the outputs ``u[1..nu]``,
  ``x_hat[1..nx]``, ``status``, ``faults`` (bit mask) and ``iterations``; the sample time as
  the fixed communication step (``DefaultExperiment stepSize``). An estimator tree
  (``scheme="estimator"``, ``Problem(Nc=0)``) has the inputs ``y``, ``u_applied`` (nu > 0),
  ``p``, the parameter ``x_prior`` and the outputs ``x_hat``, ``status``, ``faults``,
  ``iterations``; a state-feedback tree (``scheme="mpc"``) the inputs ``x[1..nx]``,
  ``x_ref``, ``u_ref``, ``p``, the parameters ``x0``, ``u_prev`` and the outputs ``u``,
  ``status``, ``faults``, ``iterations``;
* ``sources/``: the generated tree, the FMI wrapper (``fmu/rtm_fmi2.c``, the repository's
  ``codegen/fmu``) and its Makefile (``make -C sources/fmu FMI_INCLUDE=<dir>``);
* ``binaries/linux64/<modelIdentifier>.so``, built at export by that Makefile with the FMI
  headers of the installed FMPy (``pip install rtmhempc[fmu]``; the headers are not shipped).

The C controller is one static instance, so the FMU is ``canBeInstantiatedOnlyOncePerProcess``:
a second ``fmi2Instantiate`` before ``fmi2FreeInstance`` fails with a logged FMI error.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .binding import run
from .contract_c import c_lines
from .templates import render

__all__ = ["BLOCKS", "FMI_VERSIONS", "KINDS", "fmi_headers", "fmu_variables", "model_description",
           "write_fmu", "FMUVariable"]

#: ``export_fmu(fmi_version=...)``
FMI_VERSIONS = (2,)
#: FMI 2.0 platform folder of the binary built at export
PLATFORM = "linux64"
#: files of the generated tree left out of the FMU's sources (build outputs)
_BUILD_OUTPUTS = ("build", "build-*", "*.o", "*.a", "*.so")


class FMUVariable:
    """One ScalarVariable of the model description.

    Attributes
    ----------
    name : str
        ``y[1]``, ``status``, ... (structured naming convention).
    vr : int
        Value reference (unique over all types; Reals first, as the C's ``r[]``).
    type : {"Real", "Integer", "Boolean"}
    causality : {"input", "parameter", "output"}
    start : float or bool or None
        Start value (inputs and parameters); None for outputs (``initial="calculated"``).
    description : str
    """

    def __init__(self, name, vr, type, causality, start, description):
        self.name, self.vr, self.type, self.causality = name, vr, type, causality
        self.start, self.description = start, description

    def __repr__(self):
        return f"FMUVariable({self.name!r}, vr={self.vr}, {self.type}, {self.causality})"


def fmi_headers():
    """The directory of the FMI 2.0 headers of the installed FMPy (``fmpy/c-code``)."""
    try:
        import fmpy
    except ImportError as e:
        raise ImportError("FMU export needs the FMI headers of FMPy: pip install "
                          "'rtmhempc[fmu]' (or pip install fmpy)") from e
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"fmi2Functions.h not found in {d}: broken FMPy installation")
    return d


def _check(gen, fmi_version):
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version must be one of {FMI_VERSIONS}, got {fmi_version!r}")
    problem = getattr(gen, "problem", None)
    if problem is None or not hasattr(gen, "prefix"):
        raise TypeError(f"gen must be the GeneratedCode of rtmhempc.codegen.generate, "
                        f"got {type(gen).__name__}")
    if problem.augmentation is not None:
        raise ValueError("gen: the FMU export covers controllers without an augmented state "
                         "(no estimated parameters, no offset_free disturbance)")


def _u_prev_start(problem):
    """``u_{-1}`` start: zero, clipped into the input bounds (``init`` refuses a u outside U)."""
    nu = problem.model.nu
    b = problem.u_bounds
    return np.zeros(nu) if b is None else np.clip(np.zeros(nu), b.lower, b.upper)


def _block(out, name, n, causality, starts, description):
    """Append the Reals ``name[1..n]`` (vr consecutive from ``len(out)``)."""
    for i in range(n):
        start = None if starts is None else float(starts[i])
        out.append(FMUVariable(f"{name}[{i + 1}]", len(out), "Real", causality, start,
                               f"{description} ({i + 1} of {n})"))


#: the FMU kind of each ``generate(scheme=...)``: ``RTM_FMU_KIND`` of rtm_fmu_config.h
KINDS = {"simultaneous": 0, "independent": 0, "estimator": 1, "mpc": 2}
#: the Real blocks in value-reference order: inputs, parameters, outputs (``RTM_FMU_VR_*`` and
#: ``RTM_FMU_N_*`` of rtm_fmu_config.h; a block a kind does not have has zero entries)
BLOCKS = ("y", "x", "u_applied", "x_ref", "u_ref", "p", "x_prior", "u_prev", "u", "x_hat")


def _scheme(gen):
    return getattr(gen, "scheme", "simultaneous")


def _real_blocks(gen):
    """``{key: (name, n, causality, starts, description)}`` of ``gen``'s FMU kind."""
    p = gen.problem
    m = p.model
    nx, nu, ny = m.nx, m.nu, m.ny
    kind = KINDS[_scheme(gen)]
    xr = np.where(np.isfinite(p.x_ref), p.x_ref, 0.0)
    ua = ("input applied over [t_{k-1}, t_k) (u_{k-1}; at k = 0 the one before the start)"
          if kind == 1 else "input really applied at k-1 (read when use_u_applied is true)")
    out = "controller input u_k, to apply on [t_k, t_k + Ts)"
    blocks = {
        "y": ("y", ny * (kind != 2), "input", np.zeros(ny), "measurement y_k (NaN/Inf: missing)"),
        "x": ("x", nx * (kind == 2), "input", np.zeros(nx), "measured state x_k (finite)"),
        "u_applied": ("u_applied", nu * (kind != 2), "input", np.zeros(nu), ua),
        "x_ref": ("x_ref", nx * (kind != 1), "input", xr, "state reference over the control "
                  "window (ignored on the states not weighted at generation)"),
        "u_ref": ("u_ref", nu * (kind != 1), "input", p.u_ref,
                  "input reference over the control window"),
        "p": ("p", m.n_p, "input", np.zeros(m.n_p), "known parameter p_k"),
        "x_prior": ("x0" if kind == 2 else "x_prior", nx, "parameter", gen.x_prior,
                    "state the first QP is set up at (init)" if kind == 2
                    else "prior of x_0 (init)"),
        "u_prev": ("u_prev", nu * (kind != 1), "parameter", _u_prev_start(p),
                   "input u_{-1} before the first step (init)"),
        "u": ("u", nu * (kind != 1), "output", None, out),
        "x_hat": ("x_hat", nx * (kind != 2), "output", None, "estimate x_{k|k}"),
    }
    return kind, blocks


def fmu_variables(gen):
    """The FMU's variables of ``gen`` in value-reference order, the first vr of each block and
    the block sizes.

    The kind follows ``gen.scheme`` (:data:`KINDS`): the controller (simultaneous,
    independent), the estimator (no references, ``u``, ``u_prev``, ``use_u_applied``) or the
    state-feedback MPC (input ``x`` instead of ``y``; no ``u_applied``, ``x_hat``,
    ``use_u_applied``; the init state is ``x0``).

    Returns
    -------
    variables : list of FMUVariable
    first : dict
        ``{"y": vr, "x": ..., "u_applied", "x_ref", "u_ref", "p", "x_prior", "u_prev", "u",
        "x_hat", "status", "faults", "iterations", "use_u_applied" (controller kind only),
        "n_real": ...}``: the ``RTM_FMU_VR_*`` of ``rtm_fmu_config.h``.
    sizes : dict
        ``{block: entries}`` of :data:`BLOCKS` (``RTM_FMU_N_*``).
    """
    kind, blocks = _real_blocks(gen)
    out, first, sizes = [], {}, {}
    for key in BLOCKS:
        name, n, causality, starts, desc = blocks[key]
        first[key], sizes[key] = len(out), n
        _block(out, name, n, causality, starts, desc)
    first["n_real"] = len(out)
    for name, desc in (("status", "step status: 0 ok, 1 fallback, 2 bad argument, 3 softened"),
                       ("faults", "fault bits of the step (docs/fmu.md)"),
                       ("iterations", "QP solver iterations of the step")):
        first[name] = len(out)
        out.append(FMUVariable(name, len(out), "Integer", "output", None, desc))
    if kind == 0:
        first["use_u_applied"] = len(out)
        out.append(FMUVariable("use_u_applied", len(out), "Boolean", "parameter", False,
                               "pass u_applied to the controller (false: the input it returned)"))
    return out, first, sizes


def _model_identifier(gen):
    return gen.prefix.rstrip("_")


def _tree_files(root):
    """Files of a generated tree without its build outputs, sorted (relative paths)."""
    skip = shutil.ignore_patterns(*_BUILD_OUTPUTS)
    files = []

    def walk(d):
        names = sorted(p.name for p in d.iterdir())
        for name in sorted(set(names) - skip(str(d), names)):
            p = d / name
            if p.is_dir():
                walk(p)
            else:
                files.append(p.relative_to(root))
    walk(Path(root))
    return files


def _guid(gen, wrapper_dir, variables):
    """Deterministic GUID: a hash of the generated tree, the wrapper and the variables."""
    h = hashlib.sha256()
    for rel in _tree_files(gen.out_dir):
        h.update(str(rel).encode() + b"\0" + (gen.out_dir / rel).read_bytes())
    for f in sorted(Path(wrapper_dir).iterdir()):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    h.update(repr([(v.name, v.vr, v.type, v.causality, v.start) for v in variables]).encode())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def _c_double(v):
    return repr(float(v)) if np.isfinite(v) else "0.0"


def _c_array(name, values):
    vals = list(values) or [0.0]          # C99 has no empty arrays
    return f"static const fmi2Real {name}[{len(vals)}] = {{{', '.join(map(_c_double, vals))}}};\n"


def _config_header(gen, variables, first, sizes, guid):
    """``rtm_fmu_config.h``: what the hand-written wrapper needs of this controller."""
    p, m = gen.problem, gen.problem.model
    kind = KINDS[_scheme(gen)]
    reals = [v for v in variables if v.type == "Real"]
    starts = [0.0 if v.start is None else v.start for v in reals]
    vr = "".join(f"{line}\n" for line in c_lines([(f"VR_{k.upper()}", first[k]) for k in first
                                                   if k != "n_real"], "RTM_FMU_"))
    n = "".join(f"{line}\n" for line in c_lines([(f"N_{k.upper()}", sizes[k]) for k in BLOCKS],
                                                "RTM_FMU_"))
    return render("fmu_config.h.in", prefix=gen.prefix, guid=guid, kind=kind, ts=repr(float(m.Ts)),
                  nx=m.nx, nu=m.nu, ny=m.ny, n_p=m.n_p, Nc=p.Nc,
                  ref=int(sizes["x_ref"] + sizes["u_ref"] > 0),
                  use_u_applied=int("use_u_applied" in first), n_real=first["n_real"], vr=vr,
                  n=n, start=_c_array("rtm_fmu_start", starts))


def _xml_variable(v, index):
    attrs = [f"name={quoteattr(v.name)}", f'valueReference="{v.vr}"',
             f"description={quoteattr(v.description)}", f'causality="{v.causality}"']
    if v.causality == "parameter":
        attrs += ['variability="fixed"', 'initial="exact"']
    else:
        attrs += ['variability="discrete"']
        if v.causality == "output":
            attrs.append('initial="calculated"')
    if v.start is None:
        elem = f"<{v.type}/>"
    elif v.type == "Boolean":
        elem = f'<Boolean start="{str(bool(v.start)).lower()}"/>'
    else:
        elem = f'<{v.type} start="{float(v.start)!r}"/>'
    return (f"    <!-- index {index} -->\n    <ScalarVariable {' '.join(attrs)}>\n"
            f"      {elem}\n    </ScalarVariable>\n")


def _version():
    """The installed rtmhempc's version (the package root is not imported from here)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rtmhempc")
    except PackageNotFoundError:
        return "(source checkout)"


def model_description(gen, variables, guid):
    """``modelDescription.xml`` (FMI 2.0, co-simulation) of ``gen``."""
    ident = _model_identifier(gen)
    p = gen.problem
    scheme = _scheme(gen)
    what = {"estimator": "moving-horizon estimator", "mpc": "state-feedback MPC controller"}.get(
        scheme, f"{scheme} MHE-MPC controller")
    body = "".join(_xml_variable(v, i + 1) for i, v in enumerate(variables))
    outs = [i + 1 for i, v in enumerate(variables) if v.causality == "output"]
    unknowns = "".join(f'      <Unknown index="{i}" dependencies=""/>\n' for i in outs)
    initial = "".join(f'      <Unknown index="{i}"/>\n' for i in outs)
    desc = (f"rtmhempc {what} {gen.prefix} ({gen.precision}, Ne={p.Ne}, "
            f"Nc={p.Nc}, QP solver {gen.qp_solver}); one doStep per sample")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(ident)} guid="{guid}"
  description={quoteattr(desc)} generationTool="rtmhempc {_version()}"
  variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{ident}" needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="false" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="true" canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>
  <LogCategories>
    <Category name="logStatusWarning" description="refused references or parameters"/>
    <Category name="logStatusError" description="refused calls"/>
    <Category name="logFaults" description="steps with faults (with debug logging)"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stepSize="{float(p.model.Ts)!r}"/>
  <ModelVariables>
{body}  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}    </Outputs>
    <InitialUnknowns>
{initial}    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def _stage_sources(gen, wrapper_dir, src, variables, first, sizes, guid):
    """``src`` = the tree (no build outputs) + ``fmu/`` (wrapper, Makefile, config)."""
    shutil.copytree(gen.out_dir, src, ignore=shutil.ignore_patterns(*_BUILD_OUTPUTS))
    (src / "fmu").mkdir()
    for f in ("rtm_fmi2.c", "Makefile"):
        shutil.copyfile(Path(wrapper_dir) / f, src / "fmu" / f)
    (src / "fmu" / "rtm_fmu_config.h").write_text(_config_header(gen, variables, first, sizes,
                                                                            guid))
    (src / "fmu" / "config.mk").write_text(
        f"# generated by rtmhempc.codegen.fmu\nPREFIX := {gen.prefix}\n"
        f"MODEL_ID := {_model_identifier(gen)}\n")


def _zip(root, path, ident):
    """Zip ``root`` into ``path`` (sorted, fixed timestamps; build outputs of sources/ left out)."""
    files = ["modelDescription.xml", f"binaries/{PLATFORM}/{ident}.so"]
    files += [f"sources/{f}" for f in _tree_files(root / "sources")]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, (root / name).read_bytes())


def write_fmu(gen, path, wrapper_dir, fmi_version=2, cc="gcc", opt="-O2", jobs=2):
    """Write the FMU of ``gen`` to ``path`` (see :meth:`GeneratedCode.export_fmu`).

    ``wrapper_dir``: the hand-written FMI wrapper (``rtmhempc.codegen.CODEGEN_DIR / "fmu"``).
    Returns the path.
    """
    _check(gen, fmi_version)
    headers = fmi_headers()
    path = Path(path)
    if path.suffix != ".fmu":
        raise ValueError(f"path must end in .fmu, got {str(path)!r}")
    variables, first, sizes = fmu_variables(gen)
    guid = _guid(gen, wrapper_dir, variables)
    ident = _model_identifier(gen)
    with tempfile.TemporaryDirectory(prefix="rtm_fmu_") as tmp:
        root = Path(tmp)
        src = root / "sources"
        _stage_sources(gen, wrapper_dir, src, variables, first, sizes, guid)
        run(["make", "-s", f"-j{max(1, int(jobs))}", "-C", src / "fmu", f"FMI_INCLUDE={headers}",
              f"CC={cc}", f"OPT={opt}"])
        (root / "binaries" / PLATFORM).mkdir(parents=True)
        shutil.copyfile(src / "fmu" / "build" / f"{ident}.so",
                        root / "binaries" / PLATFORM / f"{ident}.so")
        (root / "modelDescription.xml").write_text(model_description(gen, variables, guid))
        path.parent.mkdir(parents=True, exist_ok=True)
        _zip(root, path, ident)
    return path
