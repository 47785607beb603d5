# A small fuzz seed: an uncompressed recording without schema records, chunk CRCs zeroed,
# and nothing after the data end record (softjam's reader needs none of it).
import struct,sys
b=open(sys.argv[1],'rb').read()
out=bytearray(b[:8]); i=8
def recs(buf):
    j=0
    while j+9<=len(buf):
        op=buf[j]; ln=struct.unpack_from('<Q',buf,j+1)[0]
        yield op, buf[j:j+9+ln]; j+=9+ln
while i+9<=len(b):
    op=b[i]; ln=struct.unpack_from('<Q',b,i+1)[0]; rec=b[i:i+9+ln]; i+=9+ln
    if op==0x03: continue
    if op==0x06:
        body=rec[9:]
        st,en,us,crc,cl=struct.unpack_from('<QQQII',body,0)
        assert cl==0
        rl=struct.unpack_from('<Q',body,32)[0]
        inner=b''.join(r for o,r in recs(body[40:40+rl]) if o!=0x03)
        nb=struct.pack('<QQQII',st,en,len(inner),0,0)+struct.pack('<Q',len(inner))+inner
        rec=bytes([6])+struct.pack('<Q',len(nb))+nb
    if op in (0x07,0x0c): continue
    out+=rec
    if op==0x0F: break
open(sys.argv[2],'wb').write(out); print(len(out))
