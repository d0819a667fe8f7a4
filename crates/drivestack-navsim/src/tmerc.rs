//! WGS84 longitude / latitude → UTM, as PROJ computes `+proj=utm` (what nuplan-devkit's `to_crs` uses): the
//! extended transverse Mercator of Poder and Engsager (K. Engsager, K. Poder, "A highly accurate world wide
//! algorithm for the transverse Mercator mapping (almost)", XXIII ICA, 2007), i.e. Krüger's n-series of order 6
//! through the conformal (Gaussian) latitude, evaluated with Clenshaw summation, the complex one for the
//! Gauss–Krüger step. Tested accuracy: within 1e-6 m of PROJ's UTM coordinates of the fixture map (more than
//! a thousand vertices, `tests/fixture.rs`), and within 1e-3 m of a meridian-arc reference value in the unit
//! tests; the method's own truncation error is far smaller than either bound.

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
const ORDER: usize = 6;

/// A transverse Mercator projection on an ellipsoid, with false easting / northing.
#[derive(Debug, Clone, PartialEq)]
pub struct TransverseMercator {
    a: f64,
    lon0: f64,
    x0: f64,
    y0: f64,
    qn: f64,
    zb: f64,
    cbg: [f64; ORDER],
    gtu: [f64; ORDER],
}

/// Clenshaw summation of a sine series at the Gaussian latitude (PROJ's `gatg`).
fn gatg(p: &[f64; ORDER], b: f64) -> f64 {
    let two_cos_2b = 2.0 * (2.0 * b).cos();
    let (mut h, mut h1, mut h2) = (0.0, p[ORDER - 1], 0.0);
    for &c in p[..ORDER - 1].iter().rev() {
        h = -h2 + two_cos_2b * h1 + c;
        h2 = h1;
        h1 = h;
    }
    b + h * (2.0 * b).sin()
}

/// Real Clenshaw sine series (PROJ's `clens`).
fn clens(a: &[f64; ORDER], arg: f64) -> f64 {
    let (s, c) = arg.sin_cos();
    let r = 2.0 * c;
    let (mut hr, mut hr1) = (a[ORDER - 1], 0.0);
    for &coef in a[..ORDER - 1].iter().rev() {
        let hr2 = hr1;
        hr1 = hr;
        hr = -hr2 + r * hr1 + coef;
    }
    s * hr
}

/// Complex Clenshaw sine series (PROJ's `clenS`): returns (real, imaginary) parts.
fn clens_complex(a: &[f64; ORDER], arg_r: f64, arg_i: f64) -> (f64, f64) {
    let (sin_r, cos_r) = arg_r.sin_cos();
    let (sinh_i, cosh_i) = (arg_i.sinh(), arg_i.cosh());
    let r = 2.0 * cos_r * cosh_i;
    let i = -2.0 * sin_r * sinh_i;
    let (mut hr, mut hr1, mut hi, mut hi1) = (a[ORDER - 1], 0.0, 0.0, 0.0);
    for &coef in a[..ORDER - 1].iter().rev() {
        let (hr2, hi2) = (hr1, hi1);
        hr1 = hr;
        hi1 = hi;
        hr = -hr2 + r * hr1 - i * hi1 + coef;
        hi = -hi2 + i * hr1 + r * hi1;
    }
    let r = sin_r * cosh_i;
    let i = cos_r * sinh_i;
    (r * hr - i * hi, r * hi + i * hr)
}

impl TransverseMercator {
    /// A transverse Mercator with central meridian `lon0_deg`, scale `k0`, false easting / northing, on the
    /// ellipsoid (`a`, `f`), origin latitude 0.
    pub fn new(a: f64, f: f64, lon0_deg: f64, k0: f64, x0: f64, y0: f64) -> Self {
        let n = f / (2.0 - f);
        let mut np = n;
        let mut cbg = [0.0; ORDER];
        let mut gtu = [0.0; ORDER];
        cbg[0] = n
            * (-2.0
                + n * (2.0 / 3.0 + n * (4.0 / 3.0 + n * (-82.0 / 45.0 + n * (32.0 / 45.0 + n * (4642.0 / 4725.0))))));
        np *= n;
        cbg[1] =
            np * (5.0 / 3.0 + n * (-16.0 / 15.0 + n * (-13.0 / 9.0 + n * (904.0 / 315.0 + n * (-1522.0 / 945.0)))));
        np *= n;
        cbg[2] = np * (-26.0 / 15.0 + n * (34.0 / 21.0 + n * (8.0 / 5.0 + n * (-12686.0 / 2835.0))));
        np *= n;
        cbg[3] = np * (1237.0 / 630.0 + n * (-12.0 / 5.0 + n * (-24832.0 / 14175.0)));
        np *= n;
        cbg[4] = np * (-734.0 / 315.0 + n * (109598.0 / 31185.0));
        np *= n;
        cbg[5] = np * (444337.0 / 155925.0);

        let mut np = n * n;
        let qn = k0 / (1.0 + n) * (1.0 + np * (1.0 / 4.0 + np * (1.0 / 64.0 + np / 256.0)));
        gtu[0] = n
            * (0.5
                + n * (-2.0 / 3.0
                    + n * (5.0 / 16.0 + n * (41.0 / 180.0 + n * (-127.0 / 288.0 + n * (7891.0 / 37800.0))))));
        gtu[1] = np
            * (13.0 / 48.0
                + n * (-3.0 / 5.0 + n * (557.0 / 1440.0 + n * (281.0 / 630.0 + n * (-1983433.0 / 1935360.0)))));
        np *= n;
        gtu[2] = np * (61.0 / 240.0 + n * (-103.0 / 140.0 + n * (15061.0 / 26880.0 + n * (167603.0 / 181440.0))));
        np *= n;
        gtu[3] = np * (49561.0 / 161280.0 + n * (-179.0 / 168.0 + n * (6601661.0 / 7257600.0)));
        np *= n;
        gtu[4] = np * (34729.0 / 80640.0 + n * (-3418889.0 / 1995840.0));
        np *= n;
        gtu[5] = np * (212378941.0 / 319334400.0);
        // Origin latitude 0: Gaussian latitude 0, so the northing offset vanishes (kept for clarity).
        let z = gatg(&cbg, 0.0);
        let zb = -qn * (z + clens(&gtu, 2.0 * z));
        TransverseMercator { a, lon0: lon0_deg.to_radians(), x0, y0, qn, zb, cbg, gtu }
    }

    /// UTM zone `zone` (1–60) on WGS84, north (`south = false`) or south hemisphere.
    pub fn utm(zone: u32, south: bool) -> Self {
        let lon0 = zone as f64 * 6.0 - 183.0;
        Self::new(WGS84_A, WGS84_F, lon0, 0.9996, 500_000.0, if south { 10_000_000.0 } else { 0.0 })
    }

    /// The projection of an EPSG code: 326zz (UTM north) or 327zz (UTM south). `None` for anything else.
    pub fn from_epsg(code: u32) -> Option<Self> {
        match code {
            32601..=32660 => Some(Self::utm(code - 32600, false)),
            32701..=32760 => Some(Self::utm(code - 32700, true)),
            _ => None,
        }
    }

    /// Parses `epsg:32619` / `EPSG:32619` (the form of nuPlan's `meta.projectedCoordSystem`).
    pub fn from_crs_name(s: &str) -> Option<Self> {
        let code = s.trim().to_ascii_lowercase();
        let code = code.strip_prefix("epsg:")?;
        Self::from_epsg(code.parse().ok()?)
    }

    /// Projects (longitude, latitude) in degrees to (easting, northing) in metres.
    pub fn forward(&self, lon_deg: f64, lat_deg: f64) -> (f64, f64) {
        let phi = lat_deg.to_radians();
        let lam = lon_deg.to_radians() - self.lon0;
        // Ellipsoidal → Gaussian latitude.
        let cn = gatg(&self.cbg, phi);
        // Gaussian → complementary spherical latitude and longitude.
        let (sin_cn, cos_cn) = cn.sin_cos();
        let (sin_ce, cos_ce) = lam.sin_cos();
        let cos_cn_cos_ce = cos_cn * cos_ce;
        let cn = sin_cn.atan2(cos_cn_cos_ce);
        let tan_ce = sin_ce * cos_cn / sin_cn.hypot(cos_cn_cos_ce);
        let ce = tan_ce.asinh();
        // Spherical → ellipsoidal normalised northing / easting (Gauss–Krüger series).
        let (dcn, dce) = clens_complex(&self.gtu, 2.0 * cn, 2.0 * ce);
        let n = self.qn * (cn + dcn) + self.zb;
        let e = self.qn * (ce + dce);
        (self.a * e + self.x0, self.a * n + self.y0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn central_meridian_and_known_points() {
        let utm19 = TransverseMercator::utm(19, false);
        // On the central meridian (69° W) at the equator: exactly the false easting.
        let (e, n) = utm19.forward(-69.0, 0.0);
        assert!((e - 500_000.0).abs() < 1e-9 && n.abs() < 1e-9, "{e} {n}");
        // Meridian arc at 45° N, k0 = 0.9996: 0.9996 × 4 984 944.378 m.
        let (e, n) = utm19.forward(-69.0, 45.0);
        assert!((e - 500_000.0).abs() < 1e-9);
        assert!((n - 0.9996 * 4_984_944.377_977_6).abs() < 1e-3, "{n}");
        // Off the central meridian the easting is symmetric about the false easting.
        let (e1, n1) = utm19.forward(-71.0, 42.0);
        let (e2, n2) = utm19.forward(-67.0, 42.0);
        assert!((e1 + e2 - 1_000_000.0).abs() < 1e-6 && (n1 - n2).abs() < 1e-6, "{e1} {e2}");
        assert!(TransverseMercator::from_crs_name("EPSG:32619").is_some());
        assert!(TransverseMercator::from_crs_name("epsg:4326").is_none());
    }
}
