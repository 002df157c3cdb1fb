"""The sensors the emulator can be: their PP/VV values, timing, accuracy and error codes.

PP and VV texts are the real units' (reference §1.3). Accuracy and the choice of error codes for each
situation are assumptions (Hokuyo's data sheets give accuracy as a band, used here as 2 σ).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MODELS", "Model"]


@dataclass(frozen=True)
class Model:
    """One sensor model."""

    name: str            # PP MODL
    product: str         # VV PROD
    firmware: str        # VV FIRM
    dmin_mm: int
    dmax_mm: int
    ares: int
    amin: int
    amax: int
    afrt: int
    scan_rpm: int
    sigma_near_mm: float       # range noise σ below 1 m
    sigma_far_rel: float       # range noise σ beyond 1 m, relative
    code_no_echo: int          # nothing hit within range, or a surface that returns nothing
    code_too_far: int          # something there, but beyond DMAX
    code_too_near: int         # closer than DMIN
    code_outside: int          # steps outside AMIN..AMAX (inside the housing)

    @property
    def period_ms(self) -> int:
        return 60_000 // self.scan_rpm


MODELS: dict[str, Model] = {
    "URG-04LX-UG01": Model(
        name="URG-04LX-UG01(Simple-URG)(Hokuyo Automatic Co.,Ltd.)",
        product="SOKUIKI Sensor URG-04LX-UG01(Simple-URG)", firmware="3.4.03(17/Dec./2012)",
        dmin_mm=20, dmax_mm=5600, ares=1024, amin=44, amax=725, afrt=384, scan_rpm=600,
        sigma_near_mm=15.0, sigma_far_rel=0.015,
        code_no_echo=1, code_too_far=6, code_too_near=19, code_outside=1),
    "UTM-30LX": Model(
        name="UTM-30LX", product="SOKUIKI Sensor TOP-URG UTM-30LX", firmware="1.1.01(16/Nov./2009)",
        dmin_mm=23, dmax_mm=60000, ares=1440, amin=0, amax=1080, afrt=540, scan_rpm=2400,
        sigma_near_mm=15.0, sigma_far_rel=0.0,
        code_no_echo=1, code_too_far=1, code_too_near=2, code_outside=1),
}
