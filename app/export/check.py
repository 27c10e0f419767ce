"""The formats' own validators on an exported file: `python -m app.export.check FILE...`.

- glTF: the Khronos glTF-Validator (npm package `gltf-validator`, run by node through
  tests/tools/gltf_validator/validate.mjs; `.ci/run` installs it with npm);
- USD: `usdchecker` when it is on PATH, else every validator of usd-core's own UsdValidation
  registry (the framework OpenUSD's newer `usdchecker` is built on; the usd-core wheel ships it but
  not the command), or, in a usd-core older than that framework, `UsdUtils.ComplianceChecker`
  (the engine of the older `usdchecker`).

Each check returns (errors, warnings, messages); the command prints them and exits 1 on errors.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

GLTF_VALIDATOR = Path(__file__).resolve().parents[2] / "tests" / "tools" / "gltf_validator"


def gltf_validator_available() -> bool:
    return shutil.which("node") is not None and (GLTF_VALIDATOR / "node_modules" / "gltf-validator").is_dir()


def check_gltf(path) -> tuple[int, int, list]:
    """(errors, warnings, [message dict]) of the Khronos glTF-Validator's report."""
    if not gltf_validator_available():
        raise RuntimeError(f"the glTF-Validator is not installed: run `npm install --prefix {GLTF_VALIDATOR}` "
                           f"(needs node)")
    res = subprocess.run(["node", str(GLTF_VALIDATOR / "validate.mjs"), str(path)], capture_output=True, text=True,
                         timeout=300)
    if res.returncode == 2 or not res.stdout:
        raise RuntimeError(res.stderr.strip() or f"glTF-Validator exit code {res.returncode}")
    report = json.loads(res.stdout)
    issues = report["issues"]
    return issues["numErrors"], issues["numWarnings"], issues["messages"]


def check_usd(path) -> tuple[int, int, list]:
    """(errors, warnings, [message str]) of usdchecker, or of every UsdValidation validator."""
    exe = shutil.which("usdchecker")
    if exe:
        res = subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=300)
        lines = [line for line in (res.stdout + res.stderr).splitlines() if line.strip()]
        errors = sum("error" in line.lower() for line in lines)
        return (max(errors, 1) if res.returncode else 0), 0, lines
    from pxr import Tf, Usd
    try:
        from pxr import UsdValidation
    except ImportError:  # usd-core before the validation framework: the old usdchecker's engine
        from pxr import UsdUtils
        checker = UsdUtils.ComplianceChecker()
        checker.CheckCompliance(str(path))
        errors, warnings = checker.GetErrors() + checker.GetFailedChecks(), checker.GetWarnings()
        return len(errors), len(warnings), [*errors, *warnings]
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        return 1, 0, [f"{path}: USD cannot open it: {str(exc).strip()}"]
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    found = UsdValidation.ValidationContext(validators).Validate(stage)
    kind = UsdValidation.ValidationErrorType
    errors = sum(e.GetType() == kind.Error for e in found)
    warnings = sum(e.GetType() == kind.Warn for e in found)
    return errors, warnings, [e.GetErrorAsString() for e in found if not e.HasNoError()]


def check(path) -> tuple[int, int, list]:
    suffix = Path(path).suffix.lower()
    return check_gltf(path) if suffix in (".glb", ".gltf") else check_usd(path)


def main(argv=None) -> int:
    failed = False
    for path in argv if argv is not None else sys.argv[1:]:
        errors, warnings, messages = check(path)
        print(f"{path}: {errors} errors, {warnings} warnings")
        for m in messages[:20]:
            print(f"  {m if isinstance(m, str) else json.dumps(m)}")
        failed |= errors > 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
