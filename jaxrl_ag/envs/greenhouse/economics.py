"""Prices and the source's reward, r = price * dFW - C * cost.

The source (`../shared/reference/seeds/000_*`, sec. III "Reward signal" and footnotes 2-3) multiplies the
hourly growth of the cumulative harvest by the cucumber price and subtracts C times the resource cost, with
prices from "Autonomous control of greenhouse compartment in Bleiswijk" (the Autonomous Greenhouse
Challenge documentation, not public). We use the 2nd AGC (2019-20) economics values that are public
(greenhouse.md A4) [V], and mark the rest [U].
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EconomicsParams:
    """Prices [EUR] and the cost weight C of the source's reward."""

    price_cucumber: float = 0.70  # EUR kg^-1 FW [U]: Dutch auction range 0.5-0.8 (1st AGC economics not found)
    price_heat: float = 0.0083  # EUR MJ^-1 [V] 2nd AGC "Economics.pdf" (~0.26 EUR m^-3 gas at 31.65 MJ m^-3)
    price_elec_peak: float = 0.08  # EUR kWh^-1 [V] 2nd AGC, 07-23 h
    price_elec_offpeak: float = 0.04  # EUR kWh^-1 [V] 2nd AGC, 23-07 h
    peak_start_h: float = 7.0  # h [V] 2nd AGC
    peak_end_h: float = 23.0  # h [V] 2nd AGC
    price_co2: float = 0.08  # EUR kg^-1 [V] 2nd AGC, first tier
    price_co2_high: float = 0.20  # EUR kg^-1 [V] 2nd AGC, above the tier
    co2_tier_kg: float = 12.0  # kg m^-2 per season [U] (the 2nd AGC files disagree: 12 kg m^-2 vs 50 kg ha^-1)
    price_water: float = 1.0  # EUR m^-3 [U]
    cost_weight: float = 1.0  # C in [0, 1] (source footnote 3): 0 ignores costs, 1 maximises net profit

    def validate(self) -> None:
        for name in ("price_cucumber", "price_heat", "price_elec_peak", "price_elec_offpeak", "price_co2",
                     "price_co2_high", "co2_tier_kg", "price_water"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"greenhouse price {name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= float(self.cost_weight) <= 1.0:
            raise ValueError(f"greenhouse cost_weight C must be in [0, 1], got {self.cost_weight}")
        if not 0.0 <= float(self.peak_start_h) <= float(self.peak_end_h) <= 24.0:
            raise ValueError("greenhouse peak hours need 0 <= peak_start_h <= peak_end_h <= 24")


def electricity_price(hour_of_day, p: EconomicsParams):
    """EUR kWh^-1 at hour_of_day [h] (peak 07-23 h)."""
    peak = (hour_of_day >= p.peak_start_h) & (hour_of_day < p.peak_end_h)
    return jnp.where(peak, p.price_elec_peak, p.price_elec_offpeak)


def co2_cost(co2_before_kg, co2_dosed_kg, p: EconomicsParams):
    """Cost [EUR m^-2] of dosing co2_dosed_kg after co2_before_kg this season (two-tier price)."""
    low = jnp.clip(p.co2_tier_kg - co2_before_kg, 0.0, co2_dosed_kg)
    return p.price_co2 * low + p.price_co2_high * (co2_dosed_kg - low)


def hourly_cost(heat_mj, elec_kwh, co2_before_kg, co2_kg, water_m3, hour_of_day, p: EconomicsParams):
    """Resource cost [EUR m^-2] of one hour: heating, electricity (peak/off-peak), CO2 (tiered), water."""
    return (
        p.price_heat * heat_mj
        + electricity_price(hour_of_day, p) * elec_kwh
        + co2_cost(co2_before_kg, co2_kg, p)
        + p.price_water * water_m3
    )


def reward(d_fw_kg, cost_eur, p: EconomicsParams):
    """The source's reward: price * dFW - C * cost [EUR m^-2]."""
    return p.price_cucumber * d_fw_kg - p.cost_weight * cost_eur
