component hobsync_egb "hobsync: the exact electronic gearbox of a gear hobbing machine, in integer counts";

description """
The table command of a hobbing machine from the leaders' encoder counts, exactly:

    C = C0 + round( K_B (B - B0) + K_Y (y - y0) + K_Z (z - z0) )

K_B, K_Y and K_Z are exact rationals (kb-num/kb-den, ky-num/ky-den, kz-num/kz-den, in C
counts per B, Y and Z count).  The references B0, y0, z0 are the counts at the rising edge
of *enable*; C0 is *c-start* then.  Rounding is to the nearest count, ties towards
+infinity, as hobsync's ElectronicGearbox.

No drift: each term is kept as an integer quotient and a remainder (0 <= r < den) and
advanced by the wrapping difference of the raw s32 counts, with 64-bit intermediates; the
rounding of the sum of the three remainders is exact (128-bit).  Nothing is accumulated in
floating point: after any number of periods the output equals the exact fraction of the
absolute counts.  The counts may wrap around s32; they must move less than 2^30 counts in
one period.

The parameters are latched at the rising edge of *enable*: a change while engaged takes
effect at the next engage.  *hobsync hal --egb NAME* writes them from the loaded job.
""";

pin in bit enable "engage: the references are taken at the rising edge";
pin in s32 b_counts "hob spindle B, raw encoder counts (may wrap)";
pin in s32 y_counts "hob shift Y, raw encoder counts (may wrap)";
pin in s32 z_counts "axial feed Z, raw encoder counts (may wrap)";
pin in s32 c_start "table C counts at engage (C0): its feedback, so it engages where it stands";
pin out s32 c_counts "the table command, counts (wraps as s32); c-start while disengaged";
pin out float c_pos "the table command as an absolute (unwrapped) count divided by c-scale";
pin out bit engaged "the law is in force";
pin out bit error "a denominator is 0 (refused to engage), or a leader jumped by 2^30 counts or more in one period";
param rw s32 kb_num = 0 "K_B numerator (C counts per B count)";
param rw u32 kb_den = 1 "K_B denominator";
param rw s32 ky_num = 0 "K_Y numerator (C counts per Y count)";
param rw u32 ky_den = 1 "K_Y denominator";
param rw s32 kz_num = 0 "K_Z numerator (C counts per Z count)";
param rw u32 kz_den = 1 "K_Z denominator";
param rw float c_scale = 1.0 "counts per unit of c-pos";

variable int was_enabled;
variable rtapi_s64 c0;
variable rtapi_s64 qb;
variable rtapi_s64 rb;
variable rtapi_s64 qy;
variable rtapi_s64 ry;
variable rtapi_s64 qz;
variable rtapi_s64 rz;
variable rtapi_s64 nb;
variable rtapi_s64 db;
variable rtapi_s64 ny;
variable rtapi_s64 dy;
variable rtapi_s64 nz;
variable rtapi_s64 dz;
variable rtapi_s32 last_b;
variable rtapi_s32 last_y;
variable rtapi_s32 last_z;

function _ "one period: advance the three terms by the counts' differences and round their sum";
license "Apache-2.0";
author "hobsync";
;;

#define JUMP_LIMIT (1L << 30)

/* the wrapping difference of two raw s32 counts (exact while |move| < 2^31) */
static inline rtapi_s64 delta(rtapi_s32 now, rtapi_s32 before) {
    return (rtapi_s64)(rtapi_s32)((rtapi_u32)now - (rtapi_u32)before);
}

/* q + r/den += num * d / den, exactly, with 0 <= r < den */
static inline void advance(rtapi_s64 *q, rtapi_s64 *r, rtapi_s64 num, rtapi_s64 den, rtapi_s64 d) {
    rtapi_s64 t = num * d + *r;  /* |num| < 2^31, |d| < 2^30, r < 2^32: fits in 63 bits */
    rtapi_s64 qq = t / den, rr = t % den;
    if (rr < 0) { rr += den; qq -= 1; }
    *q += qq;
    *r = rr;
}

FUNCTION(_) {
    rtapi_s64 d_b, d_y, d_z, total;
    __int128 num, den;

    if (!enable) {
        was_enabled = 0;
        engaged = 0;
        c_counts = c_start;
        c_pos = c_scale != 0.0 ? c_start / c_scale : 0.0;
        return;
    }
    if (!was_enabled) {
        was_enabled = 1;
        if (kb_den == 0 || ky_den == 0 || kz_den == 0) {
            error = 1;
            engaged = 0;
            c_counts = c_start;
            return;
        }
        error = 0;
        nb = kb_num; db = kb_den; ny = ky_num; dy = ky_den; nz = kz_num; dz = kz_den;
        c0 = c_start;
        qb = rb = qy = ry = qz = rz = 0;
        last_b = b_counts; last_y = y_counts; last_z = z_counts;
        engaged = 1;
    }
    if (!engaged) {
        c_counts = c_start;
        return;
    }
    d_b = delta(b_counts, last_b);
    d_y = delta(y_counts, last_y);
    d_z = delta(z_counts, last_z);
    last_b = b_counts; last_y = y_counts; last_z = z_counts;
    if (d_b >= JUMP_LIMIT || d_b <= -JUMP_LIMIT || d_y >= JUMP_LIMIT || d_y <= -JUMP_LIMIT
        || d_z >= JUMP_LIMIT || d_z <= -JUMP_LIMIT) {
        error = 1;
    }
    advance(&qb, &rb, nb, db, d_b);
    advance(&qy, &ry, ny, dy, d_y);
    advance(&qz, &rz, nz, dz, d_z);
    /* C0 + qb + qy + qz + floor(rb/db + ry/dy + rz/dz + 1/2), the fraction exactly */
    num = (__int128)rb * dy * dz + (__int128)ry * db * dz + (__int128)rz * db * dy;
    den = (__int128)db * dy * dz;
    total = c0 + qb + qy + qz + (rtapi_s64)((2 * num + den) / (2 * den));
    c_counts = (rtapi_s32)(rtapi_u32)total;
    c_pos = c_scale != 0.0 ? total / c_scale : 0.0;
}
