"""Simulators. Each registers itself by import path, so heavy dependencies load only when made."""

from jaxrl_ag.core.registry import register

register(
    "cartpole",
    "jaxrl_ag.envs.cartpole:CartPole",
    description="Gymnasium CartPole-v1, exactly (discrete push left/right)",
)
register(
    "cartpole-continuous",
    "jaxrl_ag.envs.cartpole:CartPoleContinuous",
    description="CartPole-v1 dynamics with a continuous force a*force_mag, a in [-1, 1]",
)
register(
    "aircraft",
    "jaxrl_ag.envs.aircraft.env:AircraftEnv",
    description="fighter point-mass model flown to a moving target under the thesis's pilot-model cost",
)
register(
    "greenhouse",
    "jaxrl_ag.envs.greenhouse.env:Greenhouse",
    description="cucumber greenhouse season: hourly CO2/T/RH setpoints + lamp, van Henten climate, buffer crop",
)
register(
    "croprow",
    "jaxrl_ag.envs.croprow.env:CropRow",
    description="TerraSentia skid-steer (MJX) following a procedural 120 m crop row from a 1081-beam LiDAR",
    extra="mjx",
)
register(
    "croprow-gt",
    "jaxrl_ag.envs.croprow.env:CropRow",
    description="the crop-row robot observing ground truth: forward speed, yaw rate, heading and distance error",
    extra="mjx",
    gt=True,
)
