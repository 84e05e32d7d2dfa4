"""Coefficient tables of Rosenbrock methods (Hairer-Wanner transformed form)."""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class RosenbrockTableau:
    """Coefficients of an s-stage Rosenbrock method.

    Attributes:
        order: order of the solution `y1`.
        gamma: the diagonal coefficient (same for every stage).
        a: (s, s) strictly lower, stage arguments `y0 + sum_j a_ij u_j`.
        c: (s, s) strictly lower, the `C_ij/h` couplings of the stages.
        alpha: (s,) stage times as fractions of the step.
        d: (s,) coefficients of `h df/dt` (`gamma_i` of Hairer-Wanner).
        m: (s,) solution weights.
        e: (s,) error-estimate weights.
        dense: (k, s) rows giving the dense-output coefficients.
    """

    order: int
    gamma: float
    a: np.ndarray
    c: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    m: np.ndarray
    e: np.ndarray
    dense: np.ndarray

    @property
    def num_stages(self) -> int:
        return self.a.shape[0]


def _lower(rows: list[list[float]]) -> np.ndarray:
    s = len(rows) + 1
    out = np.zeros((s, s))
    for i, row in enumerate(rows, start=1):
        out[i, : len(row)] = row
    return out


def _rodas5p() -> RosenbrockTableau:
    a_rows = [
        [3.0],
        [2.849394379747939, 0.45842242204463923],
        [-6.954028509809101, 2.489845061869568, -10.358996098473584],
        [
            2.8029986275628964,
            0.5072464736228206,
            -0.3988312541770524,
            -0.04721187230404641,
        ],
        [
            -7.502846399306121,
            2.561846144803919,
            -11.627539656261098,
            -0.18268767659942256,
            0.030198172008377946,
        ],
    ]
    # Stiffly accurate: stages 7 and 8 step on from stage 6 by the previous
    # increment, and the solution adds the last one.
    a6 = a_rows[-1]
    a_rows.append(a6 + [1.0])
    a_rows.append(a6 + [1.0, 1.0])
    c_rows = [
        [-14.155112264123755],
        [-17.97296035885952, -2.859693295451294],
        [147.12150275711716, -1.41221402718213, 71.68940251302358],
        [
            165.43517024871676,
            -0.4592823456491126,
            42.90938336958603,
            -5.961986721573306,
        ],
        [
            24.854864614690072,
            -3.0009227002832186,
            47.4931110020768,
            5.5814197821558125,
            -0.6610691825249471,
        ],
        [
            30.91273214028599,
            -3.1208243349937974,
            77.79954646070892,
            34.28646028294783,
            -19.097331116725623,
            -28.087943162872662,
        ],
        [
            37.80277123390563,
            -3.2571969029072276,
            112.26918849496327,
            66.9347231244047,
            -40.06618937091002,
            -54.66780262877968,
            -9.48861652309627,
        ],
    ]
    alpha = np.array(
        [
            0.0,
            0.6358126895828704,
            0.4095798393397535,
            0.9769306725060716,
            0.4288403609558664,
            1.0,
            1.0,
            1.0,
        ]
    )
    d = np.array(
        [
            0.21193756319429014,
            -0.42387512638858027,
            -0.3384627126235924,
            1.8046452872882734,
            2.325825639765069,
            0.0,
            0.0,
            0.0,
        ]
    )
    m = np.array(a6 + [1.0, 1.0, 1.0])
    e = np.zeros(8)
    e[-1] = 1.0
    dense = np.array(
        [
            [
                25.948786856663858,
                -2.5579724845846235,
                10.433815404888879,
                -2.3679251022685204,
                0.524948541321073,
                1.1241088310450404,
                0.4272876194431874,
                -0.17202221070155493,
            ],
            [
                -9.91568850695171,
                -0.9689944594115154,
                3.0438037242978453,
                -24.495224566215796,
                20.176138334709044,
                15.98066361424651,
                -6.789040303419874,
                -6.710236069923372,
            ],
            [
                11.419903575922262,
                2.8879645146136994,
                72.92137995996029,
                80.12511834622643,
                -52.072871366152654,
                -59.78993625266729,
                -0.15582684282751913,
                4.883087185713722,
            ],
        ]
    )
    return RosenbrockTableau(
        order=5,
        gamma=0.21193756319429014,
        a=_lower(a_rows),
        c=_lower(c_rows),
        alpha=alpha,
        d=d,
        m=m,
        e=e,
        dense=dense,
    )


RODAS5P = _rodas5p()
