"""The modified genetic algorithm (MGA) of seed 000 for ARX parameters.

models.md E.3 (seed 000 Fig. 1, reconstructed): binary encoding over parameter
boxes, fitness ``F = 1/MSE`` of the *simulated* ARX response (eq. (2)), F = 0 for
an unstable model; per generation: linear fitness scaling, roulette
reproduction, single-point crossover, bit mutation; elitism (the worst
individual is replaced by the best so far); extinction (all but the elite
re-randomised) after `stagnation_limit` generations without improvement; stop
after `generations` generations.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from orchestrator.identification.arx import ArxModel, arx_max_lag, oe_arx, simulation_mse
from orchestrator.identification.data import IoData, require_identifiable

#: progress(done, total, status): called once per generation
ProgressCallback = Callable[[int, int, str], None]

#: search boxes for (a1, a2, b1, b2), models.md E.3
DEFAULT_BOXES = ((-2.0, 0.0), (0.0, 1.0), (-3.0, 3.0), (-3.0, 3.0))


@dataclass(frozen=True)
class GaSettings:
    """Settings of the modified GA (defaults: seed 000 / models.md E.3).

    Attributes
    ----------
    boxes : tuple of (low, high)
        Search interval of each parameter a1..a_na, b1..b_nb.
    bits_per_parameter : int
        Length of each parameter's binary code [bits].
    population : int
        Number of individuals N (even, for pairwise crossover).
    generations : int
        Number of generations L_t.
    crossover_probability : float
        Probability that a pair exchanges tails at one random point.
    mutation_probability : float
        Probability that any one bit flips.
    stagnation_limit : int
        Generations L_e without a better best individual that trigger an extinction.
    scaling_factor : float
        C in linear scaling: scaled best = C x mean fitness.
    na, nb, nk : int
        ARX orders and input delay [samples].
    """

    boxes: tuple[tuple[float, float], ...] = DEFAULT_BOXES
    bits_per_parameter: int = 16
    population: int = 60
    generations: int = 100
    crossover_probability: float = 0.8
    mutation_probability: float = 0.02
    stagnation_limit: int = 15
    scaling_factor: float = 2.0
    na: int = 2
    nb: int = 2
    nk: int = 1

    def __post_init__(self) -> None:
        if len(self.boxes) != self.na + self.nb:
            raise ValueError(f"boxes must give na + nb = {self.na + self.nb} intervals, "
                             f"got {len(self.boxes)}")
        for i, (low, high) in enumerate(self.boxes):
            if not high > low:
                raise ValueError(f"boxes[{i}] must have high > low, got {(low, high)}")
        if not 1 <= self.bits_per_parameter <= 62:
            raise ValueError(f"bits_per_parameter must be in 1..62, got {self.bits_per_parameter}")
        if self.population < 2 or self.population % 2:
            raise ValueError(f"population must be even and >= 2, got {self.population}")
        if self.generations < 1:
            raise ValueError(f"generations must be >= 1, got {self.generations}")
        for name in ("crossover_probability", "mutation_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.stagnation_limit < 1:
            raise ValueError(f"stagnation_limit must be >= 1, got {self.stagnation_limit}")
        if not self.scaling_factor > 1.0:
            raise ValueError(f"scaling_factor must be > 1, got {self.scaling_factor}")


@dataclass
class GaResult:
    """Outcome of `mga_arx`.

    Attributes
    ----------
    model : ArxModel
        Best individual found by the GA.
    fitness : float
        Its fitness 1/MSE of the training simulation error [1/deg^2].
    best_fitness : numpy.ndarray
        Best fitness present in the population, initially and after each
        generation, shape (generations + 1,); elitism makes it non-decreasing.
    mean_fitness : numpy.ndarray
        Population mean fitness at the same points, shape (generations + 1,).
    extinctions : list of int
        Generations after which the population was re-randomised.
    polished : ArxModel or None
        `model` refined by output-error Levenberg-Marquardt, if requested.
    """

    model: ArxModel
    fitness: float
    best_fitness: np.ndarray
    mean_fitness: np.ndarray
    extinctions: list[int] = field(default_factory=list)
    polished: ArxModel | None = None


def arx_fitness(model: ArxModel, data: IoData) -> float:
    """Seed 000 eq. (2): F = 1/MSE of the simulated response [1/deg^2]; 0 if unstable."""
    if not model.is_stable:
        return 0.0
    mse = simulation_mse(model, data)
    return 0.0 if not np.isfinite(mse) else (np.inf if mse == 0.0 else 1.0 / mse)


def linear_scaling(fitness: np.ndarray, scaling_factor: float = 2.0) -> np.ndarray:
    """Linear fitness scaling f' = a f + b (Goldberg), mean preserved.

    The best maps to ``scaling_factor`` times the mean unless that would make
    the worst negative; then the worst maps to 0. All-equal fitness is returned
    unchanged.
    """
    mean, best, worst = fitness.mean(), fitness.max(), fitness.min()
    if best == worst:
        return fitness.copy()
    if worst > (scaling_factor * mean - best) / (scaling_factor - 1.0):
        slope = (scaling_factor - 1.0) * mean / (best - mean)
        offset = mean * (best - scaling_factor * mean) / (best - mean)
    else:
        slope = mean / (mean - worst)
        offset = -worst * mean / (mean - worst)
    return np.maximum(slope * fitness + offset, 0.0)


def decode(chromosomes: np.ndarray, settings: GaSettings) -> np.ndarray:
    """Binary chromosomes (P, n_par * bits) of 0/1 to parameters (P, n_par), MSB first."""
    bits = settings.bits_per_parameter
    n_par = len(settings.boxes)
    weights = 2 ** np.arange(bits - 1, -1, -1, dtype=np.int64)
    integers = chromosomes.reshape(len(chromosomes), n_par, bits).astype(np.int64) @ weights
    low, high = np.array(settings.boxes).T
    return low + (high - low) * integers / (2 ** bits - 1)


def mga_arx(data: IoData, settings: GaSettings = GaSettings(), seed: int | None = 0,
            polish: bool = False, progress: ProgressCallback | None = None) -> GaResult:
    """Identify an ARX model with the modified GA of seed 000.

    Parameters
    ----------
    data : IoData
        Training data (u [V], y [deg]).
    settings : GaSettings
        Encoding, population and operator settings.
    seed : int or None
        Seed of the numpy Generator; equal seeds give equal results.
    polish : bool
        Also refine the best individual by output-error LM (`oe_arx`).
    progress : callable, optional
        ``progress(generation, generations, status)`` after each generation.

    Returns
    -------
    GaResult
    """
    s = settings
    require_identifiable(data, s.na + s.nb, arx_max_lag(s.na, s.nb, s.nk), "mga")
    rng = np.random.default_rng(seed)
    length = len(s.boxes) * s.bits_per_parameter

    def evaluate(chromosomes: np.ndarray) -> np.ndarray:
        return np.array([arx_fitness(ArxModel.from_theta(theta, s.na, s.nb, s.nk,
                                                         data.sample_time), data)
                         for theta in decode(chromosomes, s)])

    population = rng.integers(0, 2, size=(s.population, length), dtype=np.int8)
    fitness = evaluate(population)
    elite = population[np.argmax(fitness)].copy()
    elite_fitness = fitness.max()
    best_history, mean_history, extinctions = [fitness.max()], [fitness.mean()], []
    stagnant = 0
    for generation in range(1, s.generations + 1):
        scaled = linear_scaling(fitness, s.scaling_factor)
        weights = scaled / scaled.sum() if scaled.sum() > 0 else None
        parents = population[rng.choice(s.population, size=s.population, p=weights)]
        children = _single_point_crossover(parents, s.crossover_probability, rng)
        flips = rng.random(children.shape) < s.mutation_probability
        children = np.where(flips, 1 - children, children).astype(np.int8)
        fitness = evaluate(children)
        # Elitist strategy, "take place of the worst": the best so far survives.
        worst = np.argmin(fitness)
        children[worst], fitness[worst] = elite, elite_fitness
        population = children
        if fitness.max() > elite_fitness:
            elite, elite_fitness = population[np.argmax(fitness)].copy(), fitness.max()
            stagnant = 0
        else:
            stagnant += 1
        if stagnant == s.stagnation_limit:
            # Extinction: everyone but the elite is replaced by random individuals.
            population = rng.integers(0, 2, size=(s.population, length), dtype=np.int8)
            population[0] = elite
            fitness = evaluate(population)
            extinctions.append(generation)
            stagnant = 0
        best_history.append(fitness.max())
        mean_history.append(fitness.mean())
        if progress is not None:
            progress(generation, s.generations, f"best F = {elite_fitness:.4g}")

    model = ArxModel.from_theta(decode(elite[None, :], s)[0], s.na, s.nb, s.nk, data.sample_time)
    result = GaResult(model, float(elite_fitness), np.array(best_history),
                      np.array(mean_history), extinctions)
    if polish:
        result.polished = oe_arx(data, initial=model)
    return result


def _single_point_crossover(parents: np.ndarray, probability: float,
                            rng: np.random.Generator) -> np.ndarray:
    """Pair parents (0,1), (2,3), ...; each pair swaps tails after one random cut."""
    children = parents.copy()
    n_pairs, length = len(parents) // 2, parents.shape[1]
    crosses = rng.random(n_pairs) < probability
    cuts = rng.integers(1, length, size=n_pairs)
    tail = np.arange(length)[None, :] >= cuts[:, None]
    swap = crosses[:, None] & tail
    first, second = children[0::2], children[1::2]
    children[0::2] = np.where(swap, second, first)
    children[1::2] = np.where(swap, first, second)
    return children
