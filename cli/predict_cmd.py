"""``ratheal predict``: Kc(t) of one scenario from the surrogate, at once.

Imports only numpy (no scikit-learn, SciPy, pandas or matplotlib unless ``--plot`` or
``--verify`` ask for them), so that it starts at once. The scenario is taken as text and checked
by :mod:`ratheal.cli.inputs`: every bad value gives one error line and exit code 2. The answer
is computed and printed by :mod:`ratheal.cli.predict_answer`, which the console entry point also
runs directly for the plain query forms (:mod:`ratheal.cli.quick_predict`).
"""

from pathlib import Path
from typing import Annotated

import typer

from ratheal.cli.app import app
from ratheal.cli.inputs import parse_days, required_positive
from ratheal.cli.option_groups import ScenarioOptions, option_group
from ratheal.cli.options import CurveDaysOpt, FormatOpt, ModelDirOpt, ModelOpt
from ratheal.cli.predict_answer import TABLE_STEP_DAYS, answer_predict, write_prediction_csv

# parse_days, required_positive, ModelDirOpt and write_prediction_csv are used by the service
# (ratheal.cli.serve) too.
__all__ = ["predict_command", "parse_days", "required_positive", "write_prediction_csv",
           "ModelDirOpt", "TABLE_STEP_DAYS"]


@app.command("predict")
@option_group("scenario", ScenarioOptions)
def predict_command(
    scenario: ScenarioOptions,
    days: CurveDaysOpt = None,
    output_format: FormatOpt = "table",
    plot: Annotated[Path | None, typer.Option(
        "--plot", metavar="FILE.png", help="Also draw the curve.")] = None,
    verify: Annotated[bool, typer.Option(
        "--verify",
        help="Also run the FE model on this scenario (minutes) and print the "
             "deviation.")] = False,
    model: ModelOpt = None,
    model_dir: ModelDirOpt = None,
) -> None:
    """Kc(t) of a scenario from the surrogate, at once: mean, 95 % band, time to heal.

    The model is the model store's current one (see `ratheal models list`), else the shipped
    one; --model PATH picks a file. Outside the paper's validity range the answer is an
    extrapolation and says so (a warning on stderr, in_validity_range false).

    Example: ratheal predict --bodyweight 400 --kax 50 --gap 1 --format json
    """
    answer_predict(scenario.bodyweight, scenario.kax, scenario.gap, days, output_format, plot,
                   verify, model, model_dir)
