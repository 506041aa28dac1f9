"""The International Standard Atmosphere, equivalent airspeed and dynamic pressure: the one place.

ISA [1] (ISO 2533:1975, identical to the U.S. Standard Atmosphere 1976 below 32 km): troposphere
with a lapse rate of 6.5 K/km from 288.15 K and 101 325 Pa at sea level to 11 km, isothermal at
216.65 K from 11 to 20 km. Geopotential altitude; valid here from -2 km to 20 km.

    T(h) = T0 - L h,  rho(h) = rho0 (T/T0)^(g/(R L) - 1)                 (0 <= h <= 11 km)
    rho(h) = rho11 exp(-g (h - 11 km) / (R T11))                          (11 km <= h <= 20 km)

EAS = TAS sqrt(rho / rho0) (same dynamic pressure 1/2 rho TAS^2 = 1/2 rho0 EAS^2).

[1] ISO 2533:1975 Standard Atmosphere; NOAA/NASA/USAF U.S. Standard Atmosphere (1976).
"""

from __future__ import annotations

import math

import numpy as np

from flutterwatch.predictor.errors import ConfigError

T0_K = 288.15
P0_PA = 101_325.0
RHO0_KG_M3 = 1.225
LAPSE_K_M = 0.0065
G_M_S2 = 9.80665
R_J_KG_K = 287.05287
GAMMA = 1.4
H11_M = 11_000.0
H20_M = 20_000.0
H_MIN_M = -2_000.0
_EXP = G_M_S2 / (R_J_KG_K * LAPSE_K_M) - 1.0  # 4.25588
T11_K = T0_K - LAPSE_K_M * H11_M  # 216.65 K
RHO11_KG_M3 = RHO0_KG_M3 * (T11_K / T0_K) ** _EXP  # 0.363918
RHO20_KG_M3 = RHO11_KG_M3 * math.exp(-G_M_S2 * (H20_M - H11_M) / (R_J_KG_K * T11_K))  # 0.088035
RHO_MAX_KG_M3 = RHO0_KG_M3 * ((T0_K - LAPSE_K_M * H_MIN_M) / T0_K) ** _EXP  # at -2 km


def _check_altitude(h: np.ndarray) -> None:
    bad = ~np.isfinite(h) | (h < H_MIN_M) | (h > H20_M)
    if np.any(bad):
        raise ConfigError(
            f"altitude {float(np.asarray(h)[bad].flat[0])!r} m is outside the standard "
            f"atmosphere modelled here ({H_MIN_M:g} to {H20_M:g} m)"
        )


def temperature_k(altitude_m):
    """ISA temperature [K] at geopotential altitude [m] (scalar or array)."""
    h = np.asarray(altitude_m, float)
    _check_altitude(h)
    return np.where(h <= H11_M, T0_K - LAPSE_K_M * h, T11_K)[()]


def density_kg_m3(altitude_m):
    """ISA density [kg/m^3] at geopotential altitude [m] (scalar or array)."""
    h = np.asarray(altitude_m, float)
    _check_altitude(h)
    tropo = RHO0_KG_M3 * ((T0_K - LAPSE_K_M * np.minimum(h, H11_M)) / T0_K) ** _EXP
    strato = RHO11_KG_M3 * np.exp(-G_M_S2 * (np.maximum(h, H11_M) - H11_M) / (R_J_KG_K * T11_K))
    return np.where(h <= H11_M, tropo, strato)[()]


def speed_of_sound_m_s(altitude_m):
    """a = sqrt(gamma R T) [m/s] (340.294 m/s at sea level)."""
    return np.sqrt(GAMMA * R_J_KG_K * temperature_k(altitude_m))[()]


def altitude_from_density(density_kg_m3_):
    """The ISA altitude [m] whose density is ``density_kg_m3_`` (scalar or array)."""
    rho = np.asarray(density_kg_m3_, float)
    bad = (
        ~np.isfinite(rho) | (rho < RHO20_KG_M3 * (1 - 1e-12)) | (rho > RHO_MAX_KG_M3 * (1 + 1e-12))
    )
    if np.any(bad):
        raise ConfigError(
            f"density {float(rho[bad].flat[0])!r} kg/m^3 is outside the standard atmosphere "
            f"from {H_MIN_M:g} m to {H20_M:g} m ({RHO20_KG_M3:.4f} to {RHO_MAX_KG_M3:.4f} kg/m^3)"
        )
    r = np.maximum(rho, RHO20_KG_M3 * (1 - 1e-12))
    tropo = (T0_K - T0_K * (np.maximum(r, RHO11_KG_M3) / RHO0_KG_M3) ** (1.0 / _EXP)) / LAPSE_K_M
    strato = H11_M - R_J_KG_K * T11_K / G_M_S2 * np.log(np.minimum(r, RHO11_KG_M3) / RHO11_KG_M3)
    return np.where(r >= RHO11_KG_M3, tropo, strato)[()]


def eas_from_tas(tas, density, sea_level_density):
    """Equivalent airspeed: TAS sqrt(rho / rho0), any consistent units."""
    return (np.asarray(tas, float) * np.sqrt(np.asarray(density, float) / sea_level_density))[()]


def tas_from_eas(eas, density, sea_level_density):
    """True airspeed: EAS sqrt(rho0 / rho), any consistent units."""
    return (np.asarray(eas, float) * np.sqrt(sea_level_density / np.asarray(density, float)))[()]


def dynamic_pressure(tas, density):
    """q = 1/2 rho V^2, any consistent units."""
    return (0.5 * np.asarray(density, float) * np.asarray(tas, float) ** 2)[()]
