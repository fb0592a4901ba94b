//! The mission's geodetic origin (`[origin]`): local metres east and north of it to
//! WGS84 latitude and longitude and back, with the `map_3d` crate.
//!
//! The local plane is the east-north-up frame at the origin, at sea level, and a local
//! point `(e, n)` stands for the point of the WGS84 ellipsoid directly below or above
//! it along the frame's up axis (an orthographic projection of the ellipsoid onto the
//! tangent plane). Both directions are exact inverses of each other to well under a
//! millimetre; the projection itself shortens distances from the origin by about
//! `d^3 / (6 R^2)` (R the Earth's radius): under 4 mm at 10 km, 3 cm at 20 km. Depth is
//! not part of it: vehicles' positions are horizontal.

use crate::geometry::Point;
use map_3d::{enu2geodetic, geodetic2enu, Ellipsoid};

/// `[origin]`: the latitude and longitude (degrees, WGS84) of the mission's `(0, 0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

impl Origin {
    /// The latitude and longitude (degrees) of local point `p`: the point of the
    /// ellipsoid whose east and north coordinates in the origin's frame are `p`'s.
    pub fn to_lat_lon(&self, p: Point) -> (f64, f64) {
        let (lat0, lon0) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        // The tangent plane's point is above the ellipsoid by about d^2 / 2R: move
        // along the frame's up axis until it is on it (d(alt)/du is 1 to first order).
        let mut u = 0.0;
        let mut lat_lon = (lat0, lon0);
        for _ in 0..4 {
            let (lat, lon, alt) = enu2geodetic(p.e, p.n, u, lat0, lon0, 0.0, Ellipsoid::WGS84);
            lat_lon = (lat, lon);
            if alt.abs() < 1e-7 {
                break;
            }
            u -= alt;
        }
        (lat_lon.0.to_degrees(), lat_lon.1.to_degrees())
    }

    /// The local point (m east, m north of the origin) of latitude `lat_deg`,
    /// longitude `lon_deg` at sea level.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> Point {
        let (e, n, _) = geodetic2enu(
            lat_deg.to_radians(),
            lon_deg.to_radians(),
            0.0,
            self.lat_deg.to_radians(),
            self.lon_deg.to_radians(),
            0.0,
            Ellipsoid::WGS84,
        );
        Point::new(e, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_points_round_trip_through_latitude_and_longitude_within_a_millimetre() {
        // A lake in the Alps, one near the equator, one far north, one across the
        // antimeridian.
        for (lat, lon) in [(46.45, 6.55), (0.5, 30.0), (69.6, 18.9), (-17.0, 179.99)] {
            let o = Origin {
                lat_deg: lat,
                lon_deg: lon,
            };
            for k in 0..=40 {
                let a = k as f64 * 0.4;
                let d = 250.0 * k as f64;
                let p = Point::new(d * a.sin(), d * a.cos());
                let (la, lo) = o.to_lat_lon(p);
                let q = o.to_local(la, lo);
                assert!(
                    p.distance(q) < 1e-3,
                    "{lat},{lon} {p:?} -> {la},{lo} -> {q:?}"
                );
            }
            let (la, lo) = o.to_lat_lon(Point::new(0.0, 0.0));
            assert!(
                (la - lat).abs() < 1e-12 && (lo - lon).abs() < 1e-12,
                "{la},{lo}"
            );
        }
    }

    #[test]
    fn a_local_metre_is_a_metre_on_the_ground_near_the_origin() {
        let o = Origin {
            lat_deg: 46.45,
            lon_deg: 6.55,
        };
        // 1 km north: about 1/111.1 of a degree of latitude there.
        let (la, lo) = o.to_lat_lon(Point::new(0.0, 1000.0));
        assert!((la - 46.45 - 1000.0 / 111_170.0).abs() < 2e-5, "{la}");
        assert!((lo - 6.55).abs() < 1e-9);
        // 10 km east: the ground distance (haversine on the mean radius, good to 0.5 %)
        // is the local one.
        let (la, lo) = o.to_lat_lon(Point::new(10_000.0, 0.0));
        let r = 6_371_000.0;
        let (p1, p2) = (46.45f64.to_radians(), la.to_radians());
        let dl = (lo - 6.55).to_radians();
        let h = ((p2 - p1) / 2.0).sin().powi(2) + p1.cos() * p2.cos() * (dl / 2.0).sin().powi(2);
        let ground = 2.0 * r * h.sqrt().asin();
        assert!((ground - 10_000.0).abs() < 50.0, "{ground}");
    }
}
