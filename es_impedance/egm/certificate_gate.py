"""The certificate gate of ``es-impedance yumi``: the controller that will run (its
:class:`es_impedance.ControllerSpec`) is certified, or an existing certificate is accepted
for it by verify's one reader, before anything moves.

:func:`certificate_gate` runs ``python -m verify CHECKPOINT --spec SPEC.json`` in its own
process (or reads ``--certificate CERT.json`` through :func:`read_gate_certificate`: a
cache, re-derived, never trusted) and says whether the controller may start. The
verifier's progress lines reach stderr as "certifying: verify: ..." while it runs
(:func:`run_verifier`); stdout carries only the gate's result line.
"""

from __future__ import annotations

import subprocess
import sys
import time

__all__ = ["certificate_gate", "read_gate_certificate", "warn_if_searched", "run_verifier", "VERIFY_TIMEOUT_S"]

#: s: the longest certification the gate waits for
VERIFY_TIMEOUT_S = 1800.0


def run_verifier(cmd: list[str], report_path: str, timeout: float = VERIFY_TIMEOUT_S) -> tuple[int, str]:
    """Run the verifier command ``cmd``; its progress lines ("verify: ...", one per check
    as it starts and ends) are passed on to stderr as they come, so a long certification
    is not silent; the rest of its stderr and its stdout (kept in ``report_path``) make
    the report. Returns (exit status, report). Raises OSError or
    subprocess.TimeoutExpired (the process is killed first)."""
    import threading

    other = []
    with open(report_path, "w+", encoding="utf-8") as report:
        proc = subprocess.Popen(cmd, stdout=report, stderr=subprocess.PIPE, text=True)
        fired = []

        def stop() -> None:  # a verifier that hangs silently is stopped too
            fired.append(True)
            proc.kill()

        watchdog = threading.Timer(timeout, stop)
        watchdog.start()
        try:
            for line in proc.stderr:
                if line.startswith("verify: "):
                    print("certifying: " + line.rstrip("\n"), file=sys.stderr, flush=True)
                else:
                    other.append(line)
            code = proc.wait()
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            watchdog.cancel()
            proc.stderr.close()
        if fired:
            raise subprocess.TimeoutExpired(cmd, timeout)
        report.seek(0)
        text = report.read()
    return code, (text + "".join(other)).strip()


def warn_if_searched(cert) -> None:
    """Print to stderr what a passing certificate did not prove (nothing if it proved all)."""
    if cert.proved:
        return
    searched = [k for k, c in cert.checks.items() if c.kind == "condition" and c.evidence != "proof"]
    if searched:
        print(f"warning: the certificate PASSED only by search for the policy conditions {', '.join(searched)} "
              f"(no counterexample found, not proved from the policy's structure)", file=sys.stderr)
    else:
        print("warning: the certificate PASSED but is not PROVED: the policy's conditions are proved; the "
              "controller's closed-loop checks (ledgers, sample rate) are simulation evidence", file=sys.stderr)


def read_gate_certificate(path: str, checkpoint: str, spec, budget: str):
    """The certificate at ``path`` through verify's one reader (schema, every check
    passed, budget >= ``budget``, policy file / spec / robot digests, structural facts
    re-derived from ``checkpoint``): the Certificate, or raises verify.CertificateError
    with a one-line reason."""
    import verify

    return verify.read_certificate(path, policy_path=checkpoint, spec=spec, budget=budget)


def certificate_gate(checkpoint: str, spec, budget: str, force: bool, certificate: str | None = None) -> bool:
    """The certificate gate for the controller that will run (``spec``).

    With ``certificate``: it is used only when verify's reader accepts it for this policy
    file and this spec (:func:`read_gate_certificate`: a cache, re-derived, never trusted).
    Otherwise ``python -m verify CHECKPOINT --spec SPEC.json --json OUT`` certifies the spec
    in its own process, and its output goes through the same reader. A pass is required
    (unless ``force``); a pass that is only searched prints a warning."""
    import os
    import tempfile

    import verify

    if certificate is not None and os.path.exists(certificate):
        t0 = time.perf_counter()
        try:
            cert = read_gate_certificate(certificate, checkpoint, spec, budget)
        except verify.CertificateError as exc:
            print(f"certificate not used: {exc}; certifying the controller that will run", file=sys.stderr)
        else:
            print(f"certificate: {certificate} passed for this policy (sha256 {cert.policy_sha256[:16]}...) and this "
                  f"controller spec; bindings and structure re-derived in {time.perf_counter() - t0:.2f} s")
            warn_if_searched(cert)
            return True
    with tempfile.TemporaryDirectory(prefix="es_cert_") as tmp:
        spec_path = os.path.join(tmp, "spec.json")
        out = certificate if certificate is not None and not os.path.exists(certificate) else os.path.join(tmp, "c.json")
        with open(spec_path, "w", encoding="utf-8") as fh:
            fh.write(spec.to_json())
        cmd = [sys.executable, "-m", "verify", str(checkpoint), "--budget", budget, "--spec", spec_path, "--json", out]
        t0 = time.perf_counter()
        try:
            code, report = run_verifier(cmd, os.path.join(tmp, "report.txt"))
        except (OSError, subprocess.TimeoutExpired) as exc:
            code, report = 2, f"could not run the verifier: {exc}"
        took = time.perf_counter() - t0
        cert, why = None, None
        if code == 0:
            try:
                cert = read_gate_certificate(out, checkpoint, spec, budget)
            except verify.CertificateError as exc:
                why = str(exc)
    if cert is not None:
        print(f"certificate: ok ({budget} budget, policy and the controller that will run at {spec.rate:g} Hz, "
              f"{took:.1f} s)" + (f"; written to {certificate}" if out == certificate else ""))
        warn_if_searched(cert)
        return True
    if why is not None:
        report += f"\nthe verifier's certificate was not accepted by the reader: {why}"
    print(report, file=sys.stderr)
    print(f"certificate: FAILED (python -m verify exit status {code}, {budget} budget, {took:.1f} s)", file=sys.stderr)
    if force:
        print("--force given: starting anyway; the stability guarantee does NOT hold for this policy", file=sys.stderr)
        return True
    return False
