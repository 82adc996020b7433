//! WGS-84 latitude/longitude ⇄ local east/north metres around an origin, on
//! the tangent plane (the radii of curvature at the origin). Good to a few
//! centimetres over the few kilometres of a mission area.
//!
//! Also the one place where headings change convention: the planner measures
//! ψ from east, counter-clockwise (radians); MAVLink measures heading from
//! north, clockwise (degrees or centidegrees).

use serde::{Deserialize, Serialize};

const A: f64 = 6_378_137.0; // WGS-84 semi-major axis, m
const F: f64 = 1.0 / 298.257_223_563;

/// A latitude/longitude in degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct LatLon {
    pub lat: f64,
    pub lon: f64,
}

impl LatLon {
    pub fn new(lat: f64, lon: f64) -> Self {
        LatLon { lat, lon }
    }

    /// From MAVLink's degrees × 1e7.
    pub fn from_e7(lat: i32, lon: i32) -> Self {
        LatLon {
            lat: lat as f64 * 1e-7,
            lon: lon as f64 * 1e-7,
        }
    }

    /// To MAVLink's degrees × 1e7.
    pub fn to_e7(self) -> (i32, i32) {
        (
            (self.lat * 1e7).round() as i32,
            (self.lon * 1e7).round() as i32,
        )
    }

    /// A usable position: finite, in range, and not MAVLink's "no position"
    /// (0, 0) that ArduPilot reports before its EKF origin is set.
    pub fn is_valid(self) -> bool {
        self.lat.is_finite()
            && self.lon.is_finite()
            && self.lat.abs() <= 90.0
            && self.lon.abs() <= 180.0
            && !(self.lat == 0.0 && self.lon == 0.0)
    }
}

/// A local east-north frame around an origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFrame {
    pub origin: LatLon,
    /// metres per radian of latitude and of longitude at the origin
    m_per_rad_lat: f64,
    m_per_rad_lon: f64,
}

impl LocalFrame {
    pub fn new(origin: LatLon) -> Self {
        let e2 = F * (2.0 - F);
        let phi = origin.lat.to_radians();
        let s = phi.sin();
        let w = (1.0 - e2 * s * s).sqrt();
        let n = A / w; // prime vertical radius
        let m = A * (1.0 - e2) / (w * w * w); // meridian radius
        LocalFrame {
            origin,
            m_per_rad_lat: m,
            m_per_rad_lon: n * phi.cos(),
        }
    }

    /// (east, north) metres of a position.
    pub fn to_local(&self, p: LatLon) -> (f64, f64) {
        let dlat = (p.lat - self.origin.lat).to_radians();
        let mut dlon = p.lon - self.origin.lon;
        if dlon > 180.0 {
            dlon -= 360.0;
        } else if dlon < -180.0 {
            dlon += 360.0;
        }
        (
            dlon.to_radians() * self.m_per_rad_lon,
            dlat * self.m_per_rad_lat,
        )
    }

    /// The position at (east, north) metres.
    pub fn to_global(&self, east: f64, north: f64) -> LatLon {
        let lat = self.origin.lat + (north / self.m_per_rad_lat).to_degrees();
        let mut lon = self.origin.lon + (east / self.m_per_rad_lon).to_degrees();
        if lon > 180.0 {
            lon -= 360.0;
        } else if lon < -180.0 {
            lon += 360.0;
        }
        LatLon { lat, lon }
    }
}

/// Planner heading (rad from east, CCW) → compass heading (rad from north, CW), in [0, 2π).
pub fn enu_to_compass(psi: f64) -> f64 {
    (std::f64::consts::FRAC_PI_2 - psi).rem_euclid(std::f64::consts::TAU)
}

/// Compass heading (rad from north, CW) → planner heading (rad from east, CCW), in (−π, π].
pub fn compass_to_enu(yaw: f64) -> f64 {
    crate::kinematics::wrap_angle(std::f64::consts::FRAC_PI_2 - yaw)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_within_a_millimetre() {
        for origin in [
            LatLon::new(22.5, 113.9),
            LatLon::new(-35.36, 149.16),
            LatLon::new(60.0, -0.5),
            LatLon::new(0.0, 179.999),
        ] {
            let f = LocalFrame::new(origin);
            for (e, n) in [
                (0.0, 0.0),
                (100.0, -50.0),
                (-2500.0, 4000.0),
                (3000.0, 3000.0),
            ] {
                let g = f.to_global(e, n);
                let (e2, n2) = f.to_local(g);
                assert!(
                    (e - e2).abs() < 1e-3 && (n - n2).abs() < 1e-3,
                    "{origin:?} {e},{n} -> {e2},{n2}"
                );
            }
        }
    }

    #[test]
    fn scale_matches_known_distances() {
        // one arc-minute of latitude is about 1843 m at 45°
        let f = LocalFrame::new(LatLon::new(45.0, 0.0));
        let (_, n) = f.to_local(LatLon::new(45.0 + 1.0 / 60.0, 0.0));
        assert!((n - 1852.0).abs() < 15.0, "{n}");
        // east is +lon, north is +lat
        let (e, _) = f.to_local(LatLon::new(45.0, 0.001));
        assert!(e > 0.0);
    }

    #[test]
    fn headings_convert_both_ways() {
        use std::f64::consts::{FRAC_PI_2, PI};
        assert!((enu_to_compass(0.0) - FRAC_PI_2).abs() < 1e-12); // east = 90°
        assert!(enu_to_compass(FRAC_PI_2).abs() < 1e-12); // north = 0°
        assert!((enu_to_compass(PI) - 3.0 * FRAC_PI_2).abs() < 1e-12); // west = 270°
        for k in -20..20 {
            let psi = k as f64 * 0.3;
            let back = compass_to_enu(enu_to_compass(psi));
            assert!(crate::kinematics::wrap_angle(back - psi).abs() < 1e-12);
        }
    }

    #[test]
    fn no_position_is_invalid() {
        assert!(!LatLon::from_e7(0, 0).is_valid());
        assert!(LatLon::from_e7(225_000_000, 1_139_000_000).is_valid());
        assert!(!LatLon::new(f64::NAN, 1.0).is_valid());
        assert!(!LatLon::new(91.0, 1.0).is_valid());
    }
}
