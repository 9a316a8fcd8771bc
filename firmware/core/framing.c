/* CRC-16/IBM-3740, COBS and the streaming frame decoder (docs/hil-protocol.md sections 3, 4). */
#include "pamrig.h"

uint16_t pamrig_crc16(const uint8_t *data, size_t length)
{
    uint16_t crc = 0xFFFFu;
    while (length--) {
        crc ^= (uint16_t)((uint16_t)(*data++) << 8);
        for (int bit = 0; bit < 8; bit++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t pamrig_cobs_encode(const uint8_t *data, size_t length, uint8_t *out, size_t capacity)
{
    size_t code_at = 0, written = 1;
    uint8_t code = 1;
    if (capacity < length + length / 254u + 1u)
        return 0;
    for (size_t i = 0; i < length; i++) {
        if (data[i] == 0) {
            out[code_at] = code;
            code = 1;
            code_at = written++;
            continue;
        }
        out[written++] = data[i];
        if (++code == 0xFF) { /* a full block of 254 data bytes, no zero implied */
            out[code_at] = code;
            code = 1;
            code_at = written++;
        }
    }
    out[code_at] = code;
    return written;
}

long pamrig_cobs_decode(uint8_t *data, size_t length)
{
    size_t read = 0, written = 0;
    while (read < length) {
        uint8_t code = data[read];
        if (code == 0 || read + code > length)
            return -1; /* a zero inside, or a code byte pointing past the end */
        read++;
        for (uint8_t k = 1; k < code; k++)
            data[written++] = data[read++];
        if (code < 0xFF && read < length)
            data[written++] = 0;
    }
    return (long)written;
}

void pamrig_decoder_init(pamrig_decoder *decoder)
{
    decoder->length = 0;
    decoder->overlong = 0;
    decoder->corrupt_frames = 0;
}

static int decode_piece(pamrig_decoder *decoder, pamrig_frame *frame)
{
    long length = pamrig_cobs_decode(decoder->buffer, decoder->length);
    const uint8_t *raw = decoder->buffer;
    if (length < (long)(PAMRIG_HEADER_LENGTH + PAMRIG_CRC_LENGTH)) {
        decoder->corrupt_frames++; /* a COBS error (-1) or too short for header and CRC */
        return 0;
    }
    size_t body = (size_t)length - PAMRIG_CRC_LENGTH;
    uint16_t received = (uint16_t)(raw[body] | (uint16_t)raw[body + 1] << 8);
    if (pamrig_crc16(raw, body) != received) {
        decoder->corrupt_frames++;
        return 0;
    }
    frame->type = raw[0];
    frame->seq = (uint32_t)raw[1] | (uint32_t)raw[2] << 8 | (uint32_t)raw[3] << 16 | (uint32_t)raw[4] << 24;
    frame->payload = raw + PAMRIG_HEADER_LENGTH;
    frame->payload_length = body - PAMRIG_HEADER_LENGTH;
    return 1;
}

int pamrig_decoder_feed(pamrig_decoder *decoder, uint8_t byte, pamrig_frame *frame)
{
    if (byte != 0) {
        if (decoder->overlong)
            return 0; /* discarding up to the next delimiter */
        if (decoder->length >= PAMRIG_MAX_ENCODED_LENGTH) {
            decoder->corrupt_frames++; /* counted once */
            decoder->overlong = 1;
            decoder->length = 0;
            return 0;
        }
        decoder->buffer[decoder->length++] = byte;
        return 0;
    }
    if (decoder->overlong) {
        decoder->overlong = 0;
        return 0;
    }
    if (decoder->length == 0)
        return 0; /* an empty piece is not a frame */
    int valid = decode_piece(decoder, frame);
    decoder->length = 0;
    return valid;
}
