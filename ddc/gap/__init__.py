r"""Sim-to-real gap diagnosis: where the nominal model disagrees with logs of the real system,
which physical effect explains it, and how far adding it closes the gap.

Public API (stable)::

    from ddc import gap
    log = gap.load_log("run1.csv", model="robot.xml", mapping="map.toml")   # -> gap.Log
    diag = gap.diagnose("robot.xml", [log, "run2.npz"], gap.DiagnoseConfig())  # -> gap.Diagnosis
    diag.best_effect          # an effect name, "a+b" (pair), "none" or "unexplained"
    diag.data                 # == diagnosis.json (ranking, explainable_fraction, where, how_far, splits, ...)
    diag.write("out/")        # diagnosis.json, report.html, *.png
    print(diag.summary())
    gap.EFFECTS               # the library: name -> Effect (units, site, signature)

``diagnosis.json`` (== ``Diagnosis.data``, also ``Diagnosis.to_dict()``) holds:
``best_effect`` (effect name | ``"a+b"`` | ``"none"`` | ``"unexplained"``), ``verdict``
(``"explained"`` | ``"none"`` | ``"unexplained"``), ``decision`` (reason and rules), ``ranking``
(significant candidates first, each ``{effect, params, params_ci, params_sd, units, gap_before,
gap_after, shrink, shrink_ci, p_value, p_adjusted, significant, shrink_per_dim, warnings, fit}``; when an effect
is named it is ``ranking[0]``; parameter names are ``"effect[target]"``, see
``ddc.gap.effects.Layout.names``), ``explainable_fraction``, ``blackbox``, ``where`` (``dims``:
per-dimension one-step/open-loop NRMSE by horizon; ``time``: windows, flagged, events;
``regimes``; ``joints``/``bodies``/``actuators``; ``shape``: each joint's implied force against its speed), ``how_far`` (held-out gap before/after the best
effect and best pair, per dimension, noise floor), ``splits``, ``logs``, ``notes`` (everything
done to the data), ``config``, ``priors``, ``timing``, ``versions``.

``diagnose(model, logs, config=None, *, out=None, **overrides)``: ``overrides`` are
``DiagnoseConfig`` fields; ``out`` also writes the report.

Command line: ``ddc gap diagnose --model M.xml --log a.npz [--log b.csv] [--map map.toml]
[--effects ...] --out DIR`` (also ``python -m ddc.gap.cli diagnose ...``).

Modules: ``logs`` (formats, validation), ``effects`` (library, θ layout, priors), ``simulate``
(augmented MJX simulator), ``dataset`` (windows, splits), ``localize`` (where), ``fit`` (LM,
uncertainty, tests), ``blackbox`` (GRU residual model), ``diagnose`` (the pipeline), ``decide``
(the decision rules), ``stability`` (the regime-stability refits), ``shape`` (the law-shape check), ``checkpoint`` (resumable fits),
``report`` (JSON/HTML/plots), ``realdata`` (the real pendulum logs), ``synth`` (synthetic logs from
MuJoCo C), ``cli``; the withheld-effect benchmark: ``plant`` (the higher-fidelity MuJoCo C plant),
``cases`` (its systems and generated cases), ``scoring`` (its scorer), ``benchmark`` (the runner).
"""
from ddc.gap.diagnose import DiagnoseConfig, Diagnosis, diagnose, redecide, resolve_model
from ddc.gap.effects import EFFECT_NAMES, EFFECTS, Effect, Layout, build_layout
from ddc.gap.logs import Log, LogError, LogMapping, load_log, load_mapping, noise_std, save_csv, save_npz
from ddc.gap.simulate import Plant, Windows

__all__ = ["DiagnoseConfig", "Diagnosis", "diagnose", "redecide", "resolve_model", "EFFECTS", "EFFECT_NAMES", "Effect", "Layout",
           "build_layout", "Log", "LogError", "LogMapping", "load_log", "load_mapping", "noise_std", "save_csv",
           "save_npz", "Plant", "Windows"]
