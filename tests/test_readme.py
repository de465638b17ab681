"""The README's Python session runs as printed (load parameters -> plant -> design -> reduce -> validate -> export)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_session():
    text = README.read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "expected one python block in the README's Python API section"
    return blocks[0]


@pytest.mark.slow
def test_readme_python_session_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(_python_session(), str(README) + ":Python API", "exec"), namespace)
    # what the session promises: a stabilising reduced controller on every load case, and the C files
    rep, export = namespace["rep"], namespace["export"]
    assert namespace["K3"].nstates == 3
    assert all(c.linear.stable and c.recovery.recoverable.tilt_deg > 0 for c in rep.cases)
    assert sorted(Path(f).name for f in export["files"]) == ["flywheel_bike_controller.c",
                                                            "flywheel_bike_controller.h"]
    assert all((tmp_path / f).is_file() for f in export["files"])
    assert "nominal True recoverable tilt" in capsys.readouterr().out


def test_version_flag(capsys):
    from importlib.metadata import version

    from validate.cli import main
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"flywheel-bike {version('flywheel-bike')}"


def test_packages_export_their_api():
    import derive
    import reduce
    import synth
    import validate

    for module, names in ((synth, ("synthesize", "fixed_structure_search", "default_weights", "SynthesisResult")),
                          (validate, ("validate_controller", "run_pipeline", "export_controller", "ValidationReport",
                                      "ClosedLoopSimulator", "SensorModel", "SuccessRule")),
                          (reduce, ("reduce", "run_reduce", "ReductionResult")),
                          (derive, ("load_parameters", "linear_plant", "load_controller", "derive_report"))):
        for name in names:
            assert name in dir(module) and name in module.__all__, (module.__name__, name)
            assert callable(getattr(module, name)), (module.__name__, name)
    with pytest.raises(AttributeError, match="module 'synth' has no attribute 'nonexistent'"):
        synth.nonexistent
